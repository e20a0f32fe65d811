//! Schemathesis (pinned in tests/openapi/requirements.txt, in the venv of scripts/setup.sh)
//! against the real binary: `pneumarm serve` on loopback, its own `/api/openapi.json`, every
//! operation, with the checks that hold for this API: no 5xx, every status, content type and
//! body as the document says. It holds the operator lease, taken first and passed as a header
//! (kept alive meanwhile, until the run itself takes or returns it: then the motion and mode
//! commands get the documented 409 `lease_required`). Bounded: a fixed seed and example count,
//! a few minutes at most.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, ExitStatus};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pneumarm_tests::{http, pneumarm, spawn_capturing};

/// Examples per operation: enough that every operation gets its coverage cases and a few
/// random ones; the whole run takes well under a minute on an idle machine.
const MAX_EXAMPLES: &str = "25";
/// The run is killed (and the test fails) past this.
const DEADLINE: Duration = Duration::from_secs(300);

#[test]
fn schemathesis_finds_the_api_as_its_openapi_document_says() {
    // Its own working directory: POST /api/recording writes there.
    let dir = std::env::temp_dir().join(format!("pneumarm-schemathesis-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut cmd = pneumarm(&["serve", "--addr", "127.0.0.1:0"]);
    cmd.current_dir(&dir);
    let srv = spawn_capturing(cmd);
    let addr = pneumarm_tests::listening_addr(&srv);
    let lease = pneumarm_tests::take_lease(addr, "schemathesis").expect("the lease");
    let retainer = Retainer::start(addr, &lease);

    let (status, report) = run_schemathesis(addr, &lease, &dir);
    drop(retainer);
    assert!(
        status.is_some(),
        "schemathesis ran past {DEADLINE:?}:\n{report}"
    );
    assert!(status.unwrap().success(), "schemathesis failed:\n{report}");
    // It tested every operation of the document and generated cases for them.
    let operations = report
        .lines()
        .find_map(|l| l.trim().strip_prefix("Tested:"))
        .map(str::trim)
        .unwrap_or_default()
        .to_owned();
    let ops: usize = operations.parse().unwrap_or(0);
    assert!(
        ops >= 15,
        "schemathesis tested {operations:?} operations:\n{report}"
    );
    assert!(report.contains(" passed"), "{report}");

    // The server took all of it and still serves and stops the arm.
    let (code, body) = http(addr, "GET", "/api/health", None);
    assert_eq!(code, 200, "{body}");
    let (code, body) = http(addr, "POST", "/api/estop", None);
    assert_eq!(code, 200, "{body}");
    let log = srv.stderr.as_ref().unwrap().lock().unwrap().clone();
    assert!(!log.contains("panicked"), "{log}");
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A thread that keeps the operator lease alive (`POST /api/lease/retain` every 300 ms) until it
/// is dropped.
struct Retainer {
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Retainer {
    fn start(addr: SocketAddr, lease: &str) -> Self {
        let done = Arc::new(AtomicBool::new(false));
        let header = format!("X-Pneumarm-Lease: {lease}\r\n");
        let thread = {
            let done = done.clone();
            std::thread::Builder::new()
                .name("lease-retainer".into())
                .spawn(move || {
                    while !done.load(Ordering::Relaxed) {
                        // Refused once the run has taken or returned it: nothing to keep then.
                        pneumarm_tests::http_with(addr, "POST", "/api/lease/retain", None, &header);
                        std::thread::sleep(Duration::from_millis(300));
                    }
                })
                .unwrap()
        };
        Self {
            done,
            thread: Some(thread),
        }
    }
}

impl Drop for Retainer {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Runs schemathesis in `dir` against the server at `addr` with `lease` as a header: its exit
/// status (`None`: killed past [`DEADLINE`]) and its whole output, stdout then stderr.
fn run_schemathesis(addr: SocketAddr, lease: &str, dir: &Path) -> (Option<ExitStatus>, String) {
    let mut cmd = Command::new(pneumarm_tests::venv_python());
    cmd.args([
        "-c",
        "import sys; from schemathesis.cli import schemathesis; \
             sys.argv[0] = 'schemathesis'; sys.exit(schemathesis())",
        "run",
        &format!("http://{addr}/api/openapi.json"),
        "--checks",
        "not_a_server_error,status_code_conformance,content_type_conformance,\
             response_schema_conformance",
        "--max-examples",
        MAX_EXAMPLES,
        "--seed",
        "1",
        "--workers",
        "1",
        "--generation-database",
        "none",
        "--request-timeout",
        "15",
        "--header",
        &format!("X-Pneumarm-Lease:{lease}"),
        "--no-color",
    ])
    .current_dir(dir);
    let mut st = spawn_capturing(cmd);
    let t0 = Instant::now();
    let status = loop {
        if let Some(status) = st.child.try_wait().unwrap() {
            break Some(status);
        }
        if t0.elapsed() > DEADLINE {
            st.child.kill().unwrap();
            st.child.wait().unwrap();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    // Its stdout to the end (the reader stops at the closed pipe), then its stderr.
    let out: Vec<String> = st.lines.iter().collect();
    let err = st.stderr.as_ref().unwrap().lock().unwrap().clone();
    (status, format!("{}\n{err}", out.join("\n")))
}
