//! End to end over ptys: the rig's boards behind pseudo-terminals (what the `hil-mock`
//! binary prints), opened by the host as serial devices through port overrides — handshake,
//! coupled teleoperation, and the link statistics over a real byte device.
#![cfg(feature = "rig")]

use hil_mock::rig::{Rig, RigOptions};
use host::bilateral::{Bilateral, EngageOptions};
use host::coupling::{Coupling, CouplingOptions};
use host::link::ArmSide;
use host::pair::{LinkOptions, PairLinks};
use host::rig::{arm_of, Clock};
use host::setup::{board_ports, connectors, Placement};
use host::state::ArmLayout;
use robot::{Chain, Robot};
use std::path::PathBuf;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teleoperation_over_ptys() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let robot = Robot::load(root.join("robots/crane-x7.toml")).expect("robot");
    let options = RigOptions {
        seed: 5,
        clock: Clock::Lockstep,
        ideal_current_loop: true,
        ..RigOptions::default()
    };
    let rig = Rig::load(
        root.join("robots/crane-x7.toml"),
        root.join("tasks/pick-place-right-to-left.toml"),
        options,
    )
    .expect("rig")
    .spawn_ptys()
    .expect("ptys");
    // Port lists in board-id order, as a person would pass --leader-ports / --follower-ports.
    let list = |arm: ArmSide| {
        let mut p: Vec<(u8, String)> = rig
            .ptys()
            .iter()
            .filter(|p| arm_of(p.arm) == arm)
            .map(|p| (p.board_id, p.path.clone()))
            .collect();
        p.sort();
        p.into_iter().map(|x| x.1).collect::<Vec<_>>()
    };
    let (lp, fp) = (list(ArmSide::Leader), list(ArmSide::Follower));
    println!("leader ptys {lp:?}\nfollower ptys {fp:?}");
    let ports = board_ports(
        &robot,
        &[ArmSide::Leader, ArmSide::Follower],
        Placement::Ports {
            leader: Some(&lp),
            follower: Some(&fp),
        },
    )
    .expect("ports");
    assert!(ports.iter().all(|p| !p.is_rig()));
    let conns = connectors(ports, robot.link.baud, |_, _| {
        Err("no in-process rig".into())
    })
    .expect("connectors");
    let mut opts = LinkOptions::for_rate(robot.boards.servo_hz);
    opts.deadline = Duration::from_millis(200);
    let mut links = PairLinks::spawn(ArmLayout::of(&robot), conns, opts);
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("handshake over ptys");
    let coupling = Coupling::new(
        links.layout().clone(),
        Chain::from_robot(&robot),
        CouplingOptions::default(),
    );
    let mut pair = Bilateral::new(links, coupling);
    pair.engage(EngageOptions::default())
        .await
        .expect("safe start over ptys");
    pair.links.reset_timing();
    let mut worst = 0.0f32;
    for k in 0..1500 {
        pair.cycle().await.expect("cycle");
        if k > 300 {
            worst = worst.max(
                pair.coupling
                    .largest_gap(&pair.links.leader, &pair.links.follower)
                    .0,
            );
        }
    }
    let c = pair.links.cycle_summary();
    println!(
        "over ptys: {} cycles, lateness {}, largest |θl − θf| {worst:.4} rad (bound 0.1)",
        c.cycles, c.lateness
    );
    for (arm, board, s) in pair.links.link_summaries() {
        println!(
            "  {arm} {board}: rtt {}, unechoed {:.3} %",
            s.round_trip,
            100.0 * s.command_loss
        );
        assert!(s.round_trip.count > 1000);
        assert_eq!(s.host_crc_rejects, 0);
    }
    assert!(worst < 0.1);
    assert!(pair.disengage(Duration::from_secs(1)).await);
    pair.links.shutdown().await;
    drop(rig);
}
