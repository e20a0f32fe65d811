//! `pneumarm-server`: the binary's library. The CLI (`cli`), the hardware boundary (`plant`), and
//! later the real-time runtime, CAN and the HTTP/WebSocket API. Clocks, sockets and threads live
//! here, never in the `pneumarm` crate.

pub mod api;
pub mod can;
pub mod cli;
pub mod lab;
pub mod plant;
pub mod record;
pub mod runtime;
