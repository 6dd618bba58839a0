//! mavedge: the MAVLink 2 edge shared by the companion and the emulator.
//!
//! - [`endpoint`]: `udpin:` / `udpout:` / `udp:` strings, IPv4 and IPv6, parsed once.
//! - [`codec`]: each datagram decoded on its own, every frame in it, with signing checks;
//!   MAVLink 2 encoding, signed when a key is set.
//! - [`signing`]: MAVLink 2 message signing (keys, timestamps, replay protection).
//! - [`peer`]: the peer a `udpin` endpoint locks on, and the foreign senders it ignores.
//! - [`queue`]: the bounded inbound queue between receive tasks and a loop.
//! - [`transport`]: UDP sockets and an in-memory pair behind one trait.
//! - [`counters`]: traffic counters, bad traffic by kind.
//! - [`tlog`]: the `.tlog` writer and reader.
//! - [`ardusub`]: ArduSub's mode numbers and pulse widths, one set for both sides.
//! - [`cli`]: the start-up the edge's binaries share (logging, argument parsing, the value parsers of
//!   their flags in [`cli::values`]).

pub mod ardusub;
pub mod cli;
pub mod codec;
pub mod counters;
pub mod endpoint;
pub mod peer;
pub mod queue;
pub mod signing;
pub mod tlog;
pub mod transport;

pub use codec::{Frame, decode_datagram, encode, encode_v1};
pub use counters::TrafficCounters;
pub use endpoint::{Endpoint, EndpointError, EndpointKind};
pub use peer::PeerLock;
pub use queue::BoundedQueue;
pub use signing::{Signing, SigningKey, SigningKeyError, Verdict};
pub use tlog::{Tlog, read_frames};
pub use transport::{Injector, MemoryTransport, Transport, UdpTransport};

/// Longest datagram read: 29 maximal MAVLink 2 frames (280 bytes each). Longer ones are not
/// MAVLink traffic from any tool we know, are dropped unread and counted (`oversize`); the
/// bound also caps the memory of a full inbound queue.
pub const MAX_DATAGRAM_LEN: usize = 8192;
