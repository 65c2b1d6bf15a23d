//! Teleoperation until something stops it.

use host::bilateral::{Bilateral, EngageOptions};
use host::error::HostError;

/// Engages `pair` and runs up to `cycles` coupled cycles; the error that stopped it (during
/// the safe start or after it), or `None` if nothing did.
pub async fn until_stopped(pair: &mut Bilateral, cycles: usize) -> Option<HostError> {
    let mut err = pair.engage(EngageOptions::default()).await.err();
    for _ in 0..cycles {
        if err.is_some() {
            break;
        }
        err = pair.cycle().await.err();
    }
    err
}
