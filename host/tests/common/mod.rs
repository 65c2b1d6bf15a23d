//! Helpers shared by the host's integration tests (each test file takes what it needs).
#![allow(dead_code)]

pub mod cli;
pub mod engaged;
pub mod hil_mock;
pub mod lerobot;
pub mod outside_reader;
pub mod readback;
pub mod reset;
#[cfg(feature = "rig")]
pub mod rig_pair;
pub mod silence;
