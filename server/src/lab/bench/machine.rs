//! What the load bench reads about the machine around the measurement: thread CPU times, load
//! average, host steal, other holders of the CPU idle-latency request (Linux `/proc`).

/// CPU time so far of this process's threads named `name` (or starting with it), ns (Linux
/// `schedstat`).
pub fn thread_cpu_ns(name: &str) -> Option<u64> {
    let tasks = std::fs::read_dir("/proc/self/task").ok()?;
    let mut total = None;
    for t in tasks.flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if comm.trim().starts_with(name) {
            let stat = std::fs::read_to_string(t.path().join("schedstat")).ok()?;
            let ns: u64 = stat.split_whitespace().next()?.parse().ok()?;
            total = Some(total.unwrap_or(0) + ns);
        }
    }
    total
}

/// Other processes holding a CPU idle-latency request (`PID name`): the request is system-wide,
/// so with one of them running, "off" rows run with it too. Reads `/proc/*/fd` (root sees all).
pub fn other_qos_holders() -> Vec<String> {
    let me = std::process::id().to_string();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for p in procs.flatten() {
        let pid = p.file_name().to_string_lossy().to_string();
        if pid == me || !pid.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        let holds = fds.flatten().any(|fd| {
            std::fs::read_link(fd.path())
                .is_ok_and(|t| t.as_os_str() == crate::runtime::qos::CPU_DMA_LATENCY)
        });
        if holds {
            let comm = std::fs::read_to_string(p.path().join("comm")).unwrap_or_default();
            out.push(format!("{pid} {}", comm.trim()));
        }
    }
    out
}

/// Steal ticks of all CPUs so far (time the hypervisor ran something else), from `/proc/stat`.
pub fn steal_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().next()?;
    cpu.split_whitespace().nth(8)?.parse().ok()
}

/// CPU time the whole process has used so far (user + system, every thread including finished
/// ones), s, from `/proc/self/stat` (in USER_HZ = 100 ticks per second on Linux).
pub fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name may hold spaces: the fields after its closing parenthesis are fixed.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// The 1/5/15-minute load averages and the CPU count, for the record.
pub fn machine_load() -> String {
    let avg = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let three: Vec<&str> = avg.split_whitespace().take(3).collect();
    format!("load average {} ({cpus} CPUs)", three.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_cpu_is_found_by_name_and_the_load_is_printed() {
        assert_eq!(thread_cpu_ns("no-such-thread-here"), None);
        let t = std::thread::Builder::new()
            .name("machine-test".into())
            .spawn(|| {
                let t0 = std::time::Instant::now();
                while t0.elapsed() < std::time::Duration::from_millis(30) {
                    std::hint::spin_loop();
                }
                thread_cpu_ns("machine-test")
            })
            .unwrap();
        assert!(t.join().unwrap().is_some_and(|ns| ns > 0));
        assert!(machine_load().starts_with("load average"));
        // This process holds no request, so it never lists itself.
        let me = format!("{} ", std::process::id());
        assert!(other_qos_holders().iter().all(|h| !h.starts_with(&me)));
    }
}
