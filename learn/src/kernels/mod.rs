//! Allocation-free inference kernels (dense, MLP, stacked LSTM) run from exported weights:
//! weights stored panel-packed as f32, bf16 or int8 and computed in f32 (see [`dense`]), or int8
//! weights computed in integers against int16-quantised activations (see [`integer`]).

pub mod dense;
pub mod integer;
pub mod isa;
pub mod lstm;
pub mod mlp;

pub use dense::{Dense, Precision};
pub use integer::QuantScratch;
pub use isa::Isa;
pub use lstm::{LstmLayer, LstmStack, FIRST_INPUT_ONLY};
pub use mlp::{Activation, Mlp};
