//! What a lower MLP (the baseline's, every primitive) is trained to output, and how its output
//! becomes the leader command `L̂(k+1)` (all in normalised units).
//!
//! The relative targets are leads over the *bilateral mirror* of a follower state: the leader
//! state that 4-channel bilateral control holds a follower state to — the same joint angles and
//! velocities, the opposite torque (position tracking `θL − θF → 0`, action and reaction
//! `τL + τF → 0`). A network then learns only what the law does not say: the tracking lag,
//! the gravity sag, the squeeze of a grip.

use serde::{Deserialize, Serialize};

/// The quantity a lower MLP predicts; [`LowerTarget::to_leader`] turns it into `L̂(k+1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LowerTarget {
    /// The leader state `L(k+1)` itself (models from before this field).
    #[default]
    Leader,
    /// Its lead over the mirror of the present follower state `F(k)`. A bias integrates in
    /// closed loop: the follower follows the command, and the next lead starts from there.
    FromFollower,
    /// Its lead over the mirror of the plan's next follower state `F̂(k+1)` (trained on the
    /// recorded `F(k+1)`): the plan carries the motion, the network only the lead.
    FromPlan,
}

impl LowerTarget {
    /// The follower state whose mirror the lead is taken over: none, `F(k)` (`follower`), or
    /// the plan's first state `F̂(k+1)` (`plan_next`).
    fn base<'a>(self, follower: &'a [f32], plan_next: &'a [f32]) -> Option<&'a [f32]> {
        match self {
            LowerTarget::Leader => None,
            LowerTarget::FromFollower => Some(follower),
            LowerTarget::FromPlan => Some(plan_next),
        }
    }

    /// Turns a network output `out` (`3·J` values `[θ…, ω…, τ…]`) into the leader state, in
    /// place: the output plus the base's mirror.
    pub fn to_leader(self, out: &mut [f32], follower: &[f32], plan_next: &[f32]) {
        if let Some(base) = self.base(follower, plan_next) {
            for (c, (o, b)) in out.iter_mut().zip(base).enumerate() {
                *o += mirror_sign(c, base.len()) * b;
            }
        }
    }

    /// Appends the training target for the leader state `leader`: the inverse of
    /// [`LowerTarget::to_leader`] with `follower` = `F(t)`, `plan_next` = `F(t+D)`.
    pub fn push_target(
        self,
        out: &mut Vec<f32>,
        leader: &[f32],
        follower: &[f32],
        plan_next: &[f32],
    ) {
        match self.base(follower, plan_next) {
            None => out.extend_from_slice(leader),
            Some(base) => out.extend(
                leader
                    .iter()
                    .zip(base)
                    .enumerate()
                    .map(|(c, (l, b))| l - mirror_sign(c, base.len()) * b),
            ),
        }
    }
}

/// +1 for the angle and velocity channels of a `dim`-value state, −1 for its torques (the last
/// third).
fn mirror_sign(channel: usize, dim: usize) -> f32 {
    if channel >= 2 * dim / 3 {
        -1.0
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_target_adds_the_mirror_of_its_own_base() {
        // One joint: [θ, ω, τ].
        let (f, plan) = ([1.0, 2.0, 3.0], [10.0, 20.0, 30.0]);
        let cases = [
            (LowerTarget::Leader, [0.5, 0.5, 0.5]),
            (LowerTarget::FromFollower, [1.5, 2.5, -2.5]),
            (LowerTarget::FromPlan, [10.5, 20.5, -29.5]),
        ];
        for (target, want) in cases {
            let mut out = [0.5; 3];
            target.to_leader(&mut out, &f, &plan);
            assert_eq!(out, want, "{target:?}");
            // The training target is the inverse.
            let mut back = Vec::new();
            target.push_target(&mut back, &want, &f, &plan);
            assert_eq!(back, [0.5; 3], "{target:?}");
        }
        let json = serde_json::to_string(&LowerTarget::FromPlan).expect("json");
        assert_eq!(json, "\"from_plan\"");
    }
}
