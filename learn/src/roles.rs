//! Which demonstration serves which role in training: target-task episodes train the upper
//! layers and the baseline, primitive-task episodes are cut into motion primitives, and every
//! episode trains the L-to-F forward model and sets the normalisation and command limits.

use crate::error::LearnError;
use crate::prepare::Demonstrations;
use std::collections::BTreeMap;

/// Positions (indices into [`Demonstrations::demos`]) of the demonstrations of each role.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Roles {
    /// Target-task demonstrations: upper LSTM, baseline lower MLP, learning-based upper LSTM.
    pub target: Vec<usize>,
    /// Primitive demonstrations, each cut into `primitives_per_demo` segments.
    pub primitive: Vec<usize>,
}

impl Roles {
    /// Every one of `count` demonstrations serves every role (no target task).
    pub fn every(count: usize) -> Self {
        Self {
            target: (0..count).collect(),
            primitive: (0..count).collect(),
        }
    }
}

/// Assigns roles by task name.
///
/// - `target_task` empty: every demonstration is a target demonstration; primitives come from
///   the demonstrations whose task is in `primitive_tasks`, or from all when that is empty.
/// - `target_task` set: the target demonstrations are that task's; primitives come from the
///   tasks in `primitive_tasks`, or, when that is empty, from every task but the target.
///
/// A target task or a primitive task without a demonstration, or an empty role, is an error
/// naming the task and listing the tasks present (with their episode counts).
pub fn assign(
    data: &Demonstrations,
    target_task: &str,
    primitive_tasks: &[String],
) -> Result<Roles, LearnError> {
    let positions = |keep: &dyn Fn(&str) -> bool| -> Vec<usize> {
        (0..data.demos.len())
            .filter(|&p| keep(&data.demos[p].task))
            .collect()
    };
    for task in primitive_tasks {
        if positions(&|t| t == task).is_empty() {
            return Err(missing(data, "primitive task", task));
        }
    }
    let target = if target_task.is_empty() {
        (0..data.demos.len()).collect()
    } else {
        let target = positions(&|t| t == target_task);
        if target.is_empty() {
            return Err(missing(data, "target task", target_task));
        }
        target
    };
    let primitive = if !primitive_tasks.is_empty() {
        positions(&|t| primitive_tasks.iter().any(|p| p == t))
    } else if target_task.is_empty() {
        (0..data.demos.len()).collect()
    } else {
        positions(&|t| t != target_task)
    };
    if primitive.is_empty() {
        return Err(LearnError::Data(format!(
            "no primitive demonstration: every episode is of the target task `{target_task}` \
             (tasks: {})",
            task_list(data)
        )));
    }
    Ok(Roles { target, primitive })
}

/// The target role alone, for a task model on a primitive library: `target_task`'s
/// demonstrations, or every one when it is empty; no primitive demonstrations.
pub fn target_only(data: &Demonstrations, target_task: &str) -> Result<Roles, LearnError> {
    let target: Vec<usize> = (0..data.demos.len())
        .filter(|&p| target_task.is_empty() || data.demos[p].task == target_task)
        .collect();
    if target.is_empty() {
        return Err(missing(data, "target task", target_task));
    }
    Ok(Roles {
        target,
        primitive: Vec::new(),
    })
}

fn missing(data: &Demonstrations, role: &str, task: &str) -> LearnError {
    LearnError::Data(format!(
        "{role} `{task}` has no episode among the {} episodes loaded (tasks: {})",
        data.demos.len(),
        task_list(data)
    ))
}

/// `task (episodes), …` of the loaded demonstrations, sorted by task name.
pub fn task_list(data: &Demonstrations) -> String {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for d in &data.demos {
        *counts.entry(d.task.as_str()).or_default() += 1;
    }
    if counts.is_empty() {
        return "none".into();
    }
    counts
        .iter()
        .map(|(t, n)| format!("`{t}` ({n} episode{})", if *n == 1 { "" } else { "s" }))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `wanted` indices out of `0..total`, evenly spread and ascending (`⌊i·total/wanted⌋`);
/// all of them when `wanted` is 0 or ≥ `total`.
pub fn spread(total: usize, wanted: usize) -> Vec<usize> {
    if wanted == 0 || wanted >= total {
        return (0..total).collect();
    }
    (0..wanted).map(|i| i * total / wanted).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::demonstrations_of_tasks;

    #[test]
    fn roles_follow_the_tasks() {
        let data = demonstrations_of_tasks(&["a", "b", "t", "a", "t"], 100);
        assert_eq!(assign(&data, "", &[]).expect("no target"), Roles::every(5));
        let r = assign(&data, "t", &[]).expect("target t");
        assert_eq!(r.target, vec![2, 4]);
        assert_eq!(r.primitive, vec![0, 1, 3]);
        let r = assign(&data, "t", &["a".into()]).expect("primitives a");
        assert_eq!(r.primitive, vec![0, 3]);
        let err = assign(&data, "x", &[]).expect_err("unknown").to_string();
        assert!(
            err.contains("`x`") && err.contains("`a` (2 episodes)"),
            "{err}"
        );
        let err = assign(&data, "t", &["z".into()]).expect_err("unknown primitive");
        assert!(err.to_string().contains("`z`"), "{err}");
        let only = demonstrations_of_tasks(&["t", "t"], 100);
        let err = assign(&only, "t", &[])
            .expect_err("no primitive")
            .to_string();
        assert!(err.contains("no primitive"), "{err}");
    }

    #[test]
    fn spread_is_even_and_bounded() {
        assert_eq!(spread(50, 0).len(), 50);
        assert_eq!(spread(4, 9), vec![0, 1, 2, 3]);
        assert_eq!(spread(10, 5), vec![0, 2, 4, 6, 8]);
        let s = spread(50, 30);
        assert_eq!(s.len(), 30);
        assert!(s.windows(2).all(|w| w[0] < w[1]) && s[29] < 50, "{s:?}");
    }
}
