//! `host::wiring::Setup`, what every `hpm` command opens, reached from a test: on the
//! in-process rig every board of both arms answers; a rig-only flag without the rig, and a
//! hardware robot file without ports, are refused with what to change.

use host::link::ArmSide;
use host::wiring::{RigArgs, Setup};
use std::path::{Path, PathBuf};

const TASK: &str = "tasks/pick-place-right-to-left.toml";

fn args() -> RigArgs {
    RigArgs {
        robot: PathBuf::from("robots/crane-x7.toml"),
        rig: false,
        leader_ports: None,
        follower_ports: None,
        baud: None,
        seed: 1,
        realtime: false,
        ideal_current_loop: true,
        ptys: false,
        faults: None,
        lockstep: false,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn setup_on_the_rig_reaches_every_board_of_both_arms() {
    let rig = RigArgs::on_the_rig(PathBuf::from("robots/crane-x7.toml"), 1, true);
    let mut setup = Setup::open(&rig, Path::new(TASK), 7).await.expect("opens");
    setup.wait_ready().await.expect("every board answers");
    let boards = setup.robot.boards().len();
    for arm in [ArmSide::Leader, ArmSide::Follower] {
        let answering = setup
            .links
            .boards()
            .iter()
            .filter(|b| b.arm == arm && b.ready)
            .count();
        assert_eq!(answering, boards, "{arm:?}");
    }
    let (_, links, rig) = setup.split();
    assert!(rig.present());
    links.shutdown().await;
}

/// Why `Setup::open` refuses `args` (it must), as printed.
async fn refusal(args: &RigArgs, what: &str) -> String {
    let err = Setup::open(args, Path::new(TASK), 1)
        .await
        .err()
        .unwrap_or_else(|| panic!("{what}: opened"));
    let msg = format!("{err:#}");
    println!("{msg}");
    msg
}

#[tokio::test]
async fn setup_refuses_what_cannot_be_wired() {
    // The shipped robot file gives no ports: without --rig nothing says where the boards are.
    let msg = refusal(&args(), "no ports, no rig").await;
    assert!(
        msg.contains("joints[0].port is not set") && msg.contains("--rig"),
        "{msg}"
    );

    // One port too few.
    let ports = |arm: &str, n: usize| {
        let list: Vec<String> = (1..=n).map(|i| format!("/dev/hpm-{arm}-{i}")).collect();
        Some(list.join(","))
    };
    let short = RigArgs {
        leader_ports: ports("leader", 6),
        follower_ports: ports("follower", 7),
        ..args()
    };
    let msg = refusal(&short, "6 ports for 7 boards").await;
    assert!(
        msg.contains("--leader-ports: 6 ports given") && msg.contains("7 boards"),
        "{msg}"
    );

    // A rig-only flag on hardware ports.
    let on_ports = RigArgs {
        leader_ports: ports("leader", 7),
        follower_ports: ports("follower", 7),
        realtime: true,
        ..args()
    };
    let msg = refusal(&on_ports, "--realtime off the rig").await;
    assert!(
        msg.contains("--realtime is an option of the in-process emulated rig"),
        "{msg}"
    );
}
