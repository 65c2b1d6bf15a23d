//! Allocation-free inference kernels (dense, MLP, stacked LSTM) run from exported weights:
//! f32 compute, weights stored panel-packed as f32, bf16 or int8 (see [`dense`]).

pub mod dense;
pub mod isa;
pub mod lstm;
pub mod mlp;

pub use dense::{Dense, Precision};
pub use isa::Isa;
pub use lstm::{LstmLayer, LstmStack};
pub use mlp::{Activation, Mlp};
