//! A board reset mid-stream: the pair stops with the board named, the link comes back, and
//! no board is energised again without an explicit Arm. Shared by the in-process and the
//! pty-subprocess variants.

use host::bilateral::Bilateral;
use host::error::HostError;
use host::link::ArmSide;
use host::pair::LinkNote;
use protocol::Mode;

/// Engages `pair` and runs it until the reset of `arm` board `board` (injected by the rig)
/// stops it; then keeps cycling for 1,500 cycles and asserts that the board reconnected,
/// that every board stayed out of the energised modes after it, and that the link counted
/// exactly one loss.
pub async fn expect_reset_recovered(pair: &mut Bilateral, arm: ArmSide, board: u8) {
    // The fault may hit during the safe start or after it: either way it must stop the pair.
    let err = super::engaged::until_stopped(pair, 5000)
        .await
        .expect("the reset must stop teleoperation");
    println!("stopped by: {err}");
    assert!(
        matches!(&err, HostError::LostWhileArmed { arm: a, board: b, .. } if *a == arm && *b == board),
        "{err}"
    );
    assert!(!pair.is_armed());
    // Keep cycling: the link comes back, and every board stays Stopped.
    let mut reconnected = false;
    let mut stopped_cycles = 0;
    for _ in 0..1500 {
        let notes = pair.links.next_cycle().await.expect("cycle after reset");
        reconnected |= notes.iter().any(
            |n| matches!(n, LinkNote::Reconnected { arm: a, board: b } if *a == arm && *b == board),
        );
        pair.links.finish_cycle();
        let all_stopped = pair
            .links
            .boards()
            .iter()
            .all(|s| s.mode() == Some(Mode::Stopped));
        if reconnected && all_stopped {
            stopped_cycles += 1;
        }
        assert!(
            pair.links.boards().iter().all(|s| !matches!(
                s.mode(),
                Some(
                    Mode::BilateralFollower
                        | Mode::BilateralLeader
                        | Mode::PositionHold
                        | Mode::Torque
                )
            )) || !reconnected,
            "a board was energised again without an Arm"
        );
    }
    println!("reconnected: {reconnected}; cycles with every board Stopped afterwards: {stopped_cycles} (need ≥ 500)");
    assert!(reconnected, "{arm} board {board} must come back");
    assert!(stopped_cycles >= 500);
    let losses = pair
        .links
        .boards()
        .iter()
        .find(|s| s.arm == arm && s.board == board)
        .map(|s| s.losses);
    assert_eq!(losses, Some(1));
}
