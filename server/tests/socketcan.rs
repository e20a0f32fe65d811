//! The SocketCAN backend on a real kernel socket (`vcan0`). Skips, saying why, where the kernel
//! has no AF_CAN or no vcan0 (as on the build machine); on a host with
//! `ip link add dev vcan0 type vcan && ip link set up vcan0` it runs.
#![cfg(target_os = "linux")]

use std::time::Duration;

use pneumarm_server::can::frame::CanFrame;
use pneumarm_server::can::socketcan::{MASTER_FILTERS, NODE_FILTERS, SocketCanTransport};
use pneumarm_server::can::transport::{CanTransport, TransportError};

fn open(filters: &[(u32, u32)]) -> Option<SocketCanTransport> {
    match SocketCanTransport::open("vcan0", filters) {
        Ok(t) => Some(t),
        Err(TransportError::Setup { what, source }) => {
            let why = match source.raw_os_error() {
                Some(97) => "the kernel lacks AF_CAN (EAFNOSUPPORT)".to_string(),
                Some(19) => "there is no vcan0 interface (ENODEV)".to_string(),
                _ => format!("{what}: {source}"),
            };
            eprintln!("skipped: SocketCAN runtime test: {why}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn frames_cross_vcan0_through_the_filters() {
    let Some(mut master) = open(&MASTER_FILTERS) else {
        return;
    };
    let Some(mut nodes) = open(&NODE_FILTERS) else {
        return;
    };
    let sync = CanFrame::new(0x080, &[]).unwrap();
    let tpdo = CanFrame::new(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    let other = CanFrame::new(0x555, &[9]).unwrap();
    master.send(&other).unwrap();
    master.send(&sync).unwrap();
    assert_eq!(
        nodes.recv(Duration::from_secs(1)).unwrap(),
        Some(sync),
        "0x555 filtered out"
    );
    nodes.send(&tpdo).unwrap();
    assert_eq!(master.recv(Duration::from_secs(1)).unwrap(), Some(tpdo));
    assert_eq!(master.recv(Duration::ZERO).unwrap(), None);
}
