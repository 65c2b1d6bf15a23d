//! The end of a command at the bench (`hpm teleop`, `hpm run`, `hpm jog`): with a person at
//! the terminal both arms hold, in PositionHold, until Enter; with nobody there nothing is
//! held. Driven on the rig with the operator's terminal scripted (`Terminal::from_channel`),
//! so no tty is needed.

use host::link::ArmSide;
use host::terminal::{hold_until_released_on, Terminal};
use host::wiring::{RigArgs, Setup};
use protocol::Mode;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn rig_args() -> RigArgs {
    RigArgs::on_the_rig(PathBuf::from("robots/crane-x7.toml"), 5, true)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_attended_terminal_holds_both_arms_until_enter() {
    let task = Path::new("tasks/pick-place-right-to-left.toml");
    let mut setup = Setup::open(&rig_args(), task, 5).await.expect("rig");
    setup.wait_ready().await.expect("boards ready");
    let (_, mut pair, _rig) = setup.bilateral();

    // Nobody at the terminal: returns at once, nothing armed.
    let (_tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let mut nobody = Terminal::from_channel(rx, false);
    let t = Instant::now();
    hold_until_released_on(&mut pair.links, &mut pair.coupling, &mut nobody).await;
    assert!(t.elapsed() < Duration::from_millis(200));
    assert!(pair.links.all_in(ArmSide::Follower, Mode::Stopped));

    // A person: both arms hold until Enter, 400 ms later.
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let mut person = Terminal::from_channel(rx, true);
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(400)).await;
        let _ = tx.send(Some(String::new()));
        // The person stays at the terminal (the sender lives on until the test ends).
        tokio::time::sleep(Duration::from_secs(30)).await;
    });
    let t = Instant::now();
    hold_until_released_on(&mut pair.links, &mut pair.coupling, &mut person).await;
    let held = t.elapsed();
    println!("held for {held:?}");
    assert!(held >= Duration::from_millis(400), "{held:?}");
    for arm in [ArmSide::Leader, ArmSide::Follower] {
        assert!(
            pair.links.all_in(arm, Mode::PositionHold),
            "{arm:?} not holding"
        );
    }
    pair.links.shutdown().await;
}
