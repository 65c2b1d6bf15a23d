//! Links to joint-controller boards.
//!
//! - [`framed`]: a framed, sequence-numbered message stream over any byte transport (serial
//!   port, pty, TCP to QEMU, in-process pipe);
//! - [`session`]: the board protocol on top of it: handshake, configure, arm, stop, ping;
//! - [`transport`]: opening and reopening those transports;
//! - [`board`]: one tokio task per board, streaming and reconnecting;
//! - [`stats`]: latency, loss and reject counts per link;
//! - [`error`]: what can go wrong, naming the board and the values involved.

pub mod board;
pub mod error;
pub mod framed;
pub mod session;
pub mod stats;
pub mod transport;

pub use board::{spawn_board, ArmSide, BoardEvent, BoardHandle, BoardRequest, BoardSpec, Found};
pub use error::LinkError;
pub use framed::FramedLink;
pub use session::{BoardInfo, BoardSession};
pub use stats::{LinkStats, LinkSummary};
pub use transport::{BoxIo, Connector, Transport};
