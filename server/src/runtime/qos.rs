//! Scheduling quality of service for the real-time threads: a real-time priority for the thread
//! that keeps time ([`raise_priority`]), and the CPU idle-latency request (Linux PM QoS) for the
//! life of the control loop ([`CpuLatencyQos`]).
//!
//!
//! An idle CPU that enters a halt or deeper idle state takes time to come back when the loop's
//! timer fires; on a VM the halted vCPU must be rescheduled by the host, which measured up to
//! 1-3 ms here (the p99.9 of the loop's wake-up lateness on an idle machine, `pneumarm bench
//! load`). Real-time Linux practice (cyclictest does it by default) keeps `/dev/cpu_dma_latency`
//! open with a small value written: while the file is open, the cpuidle governor only picks
//! states that resume within that many µs (0: it polls instead of halting). The kernel drops the
//! request when the file is closed, also when the process dies, so it cannot outlive the loop.
//! The price: idle CPUs poll, so the host sees them busy (and a laptop uses more power).

use std::fs::File;
use std::io::Write;

/// The system-wide CPU latency request file.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// A held CPU latency request; dropping it releases the request.
#[derive(Debug)]
pub struct CpuLatencyQos {
    file: Option<File>,
    latency_us: Option<i32>,
}

impl CpuLatencyQos {
    /// No request (config off, or not permitted).
    pub fn none() -> Self {
        Self {
            file: None,
            latency_us: None,
        }
    }

    /// Requests idle states that resume within `latency_us` µs on every CPU, for as long as the
    /// value lives; `None` asks for nothing. Where the request file cannot be opened (no
    /// permission, not Linux) it logs a warning and the loop runs without it.
    pub fn hold(latency_us: Option<u32>) -> Self {
        let Some(us) = latency_us else {
            return Self::none();
        };
        let value = i32::try_from(us).unwrap_or(i32::MAX);
        match open_request(CPU_DMA_LATENCY, value) {
            Ok(file) => {
                tracing::info!(
                    latency_us = value,
                    "holding the CPU idle-latency request ({CPU_DMA_LATENCY})"
                );
                Self {
                    file: Some(file),
                    latency_us: Some(value),
                }
            }
            Err(e) => {
                tracing::warn!(
                    "control.cpu_latency_qos_us = {us}: cannot hold {CPU_DMA_LATENCY} ({e}); \
                     idle CPUs may wake the loop late"
                );
                Self::none()
            }
        }
    }

    /// The latency held, µs (`None`: no request in force).
    pub fn latency_us(&self) -> Option<i32> {
        self.file.as_ref().and(self.latency_us)
    }
}

impl Drop for CpuLatencyQos {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            tracing::info!("released the CPU idle-latency request");
        }
    }
}

/// Opens `path` for writing and writes `value` as the kernel's binary s32 request.
fn open_request(path: &str, value: i32) -> std::io::Result<File> {
    let mut f = std::fs::OpenOptions::new().write(true).open(path)?;
    f.write_all(&value.to_ne_bytes())?;
    f.flush()?;
    Ok(f)
}

/// Asks the OS for a real-time (FIFO, mid-range) priority for the calling thread, named `what` in
/// the log: on a busy machine a normal thread is preempted for milliseconds. The control loop
/// asks for it, and so does `can-nodes`, which stands in for nodes that run on their own
/// microcontrollers. Without the privilege the thread runs as is, with a warning.
pub fn raise_priority(what: &str) {
    #[cfg(target_os = "linux")]
    {
        use thread_priority::unix::{
            RealtimeThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy,
            thread_native_id,
        };
        use thread_priority::{ThreadPriority, ThreadPriorityValue};
        let Ok(value) = ThreadPriorityValue::try_from(50u8) else {
            return;
        };
        match set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        ) {
            Ok(()) => tracing::info!("{what} runs at real-time priority (SCHED_FIFO)"),
            Err(e) => tracing::warn!("{what} keeps normal priority: {e:?}"),
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = what;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_holds_nothing() {
        assert_eq!(CpuLatencyQos::hold(None).latency_us(), None);
    }

    #[test]
    fn a_request_is_written_as_a_binary_s32() {
        let dir = std::env::temp_dir().join(format!("pneumarm-qos-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("request");
        std::fs::write(&path, b"").unwrap();
        let f = open_request(path.to_str().unwrap(), 20).unwrap();
        drop(f);
        assert_eq!(std::fs::read(&path).unwrap(), 20i32.to_ne_bytes());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_request_file_is_an_error_not_a_panic() {
        assert!(open_request("/nonexistent/pneumarm/cpu_dma_latency", 0).is_err());
    }
}
