//! Helpers of the server crate's integration tests: the client side of the system tests
//! (`pneumarm_tests`: child processes, HTTP, WebSocket, the Python peers) and the server in this
//! process ([`in_process`]). Each test crate uses a part of it.
#![allow(dead_code, unused_imports)]

pub mod in_process;

pub use pneumarm_tests::*;
