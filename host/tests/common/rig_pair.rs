//! A bilateral pair on a fresh in-process emulated rig, every board ready.

use host::bilateral::Bilateral;
use host::coupling::{Coupling, CouplingOptions};
use host::rig::{rig_links, Clock, InProcessRig, RigOptions};
use robot::{Chain, Robot};
use std::path::PathBuf;
use std::time::Duration;

/// The task every pair test runs.
pub const TASK: &str = "tasks/pick-place-right-to-left.toml";

/// A bilateral pair on a fresh lockstep rig (ideal current loop, `seed`) doing [`TASK`],
/// every board ready, and its robot; keep the rig alive while the pair runs.
pub async fn rig_pair(seed: u64) -> (InProcessRig, Bilateral, Robot) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let robot_path = root.join("robots/crane-x7.toml");
    let robot = Robot::load(&robot_path).expect("robot file");
    let options = RigOptions {
        seed,
        clock: Clock::Lockstep,
        ideal_current_loop: true,
        ..RigOptions::default()
    };
    let mut rig = InProcessRig::spawn(&robot_path, &root.join(TASK), options).expect("rig");
    let mut links = rig_links(&robot, &mut rig, None).expect("links");
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("boards ready");
    let coupling = Coupling::new(
        links.layout().clone(),
        Chain::from_robot(&robot),
        CouplingOptions::default(),
    );
    (rig, Bilateral::new(links, coupling), robot)
}
