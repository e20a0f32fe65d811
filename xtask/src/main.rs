//! `cargo xtask web`: builds the operator console for the browser into `web-dist/` at the repo
//! root, which `pneumarm serve` serves at `/`.
//!
//! Steps: `cargo build` of `pneumarm-console` for wasm32 in the size-tuned `web` profile, then
//! wasm-bindgen through the `wasm-bindgen-cli-support` library (pinned in Cargo.lock, so the
//! bindings always match the `wasm-bindgen` the wasm was built with; docs/design.md §6), then the page.
//! No wasm-opt: Debian's binaryen breaks the module (docs/design.md §6).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{Context, Result, bail};

const CRATE: &str = "pneumarm-console";
const WASM_NAME: &str = "pneumarm_console";
const TARGET: &str = "wasm32-unknown-unknown";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("web") => web(&args[1..]),
        Some("-h" | "--help") | None => {
            println!("{}", usage());
            Ok(())
        }
        Some(other) => Err(anyhow::anyhow!("unknown task `{other}`\n{}", usage())),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn usage() -> &'static str {
    "usage: cargo xtask web [--profile NAME] [--out DIR]\n\
     \n\
     web   build the console (wasm32, profile `web`), run wasm-bindgen, write the page to DIR\n\
     \x20     (default: web-dist/ at the repo root)"
}

/// Options of `web`.
struct WebOpts {
    profile: String,
    out_dir: PathBuf,
}

fn parse_web(args: &[String], root: &Path) -> Result<WebOpts> {
    let mut opts = WebOpts {
        profile: "web".into(),
        out_dir: root.join("web-dist"),
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--profile" => opts.profile = it.next().context("--profile needs a name")?.clone(),
            "--out" => opts.out_dir = PathBuf::from(it.next().context("--out needs a directory")?),
            other => bail!("unknown option `{other}`\n{}", usage()),
        }
    }
    Ok(opts)
}

fn web(args: &[String]) -> Result<()> {
    let root = workspace_root();
    let opts = parse_web(args, &root)?;
    check_bindgen_pin(&root.join("Cargo.lock"))?;

    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(&cargo)
        .current_dir(&root)
        .args([
            "build",
            "--locked",
            "--lib",
            "--package",
            CRATE,
            "--target",
            TARGET,
        ])
        .args(["--profile", &opts.profile])
        .status()
        .with_context(|| format!("running {cargo}"))?;
    if !status.success() {
        bail!("the wasm build failed ({status})");
    }

    let target_dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    // Cargo names the `dev` profile's folder `debug`.
    let profile_dir = if opts.profile == "dev" {
        "debug"
    } else {
        &opts.profile
    };
    let wasm = target_dir
        .join(TARGET)
        .join(profile_dir)
        .join(format!("{WASM_NAME}.wasm"));

    // Build into a fresh folder next to the output and swap it in, so a server that is serving
    // the old files never sees half of the new ones.
    let staging = opts.out_dir.with_extension("staging");
    if staging.exists() {
        std::fs::remove_dir_all(&staging)
            .with_context(|| format!("clearing {}", staging.display()))?;
    }
    std::fs::create_dir_all(&staging)?;
    wasm_bindgen_cli_support::Bindgen::new()
        .input_path(&wasm)
        .out_name(WASM_NAME)
        .web(true)?
        .typescript(false)
        // The library default (unlike the CLI's) leaves `init()` without the wasm's URL.
        .omit_default_module_path(false)
        .remove_name_section(true)
        .remove_producers_section(true)
        .generate(&staging)
        .with_context(|| format!("wasm-bindgen on {}", wasm.display()))?;
    let page = root.join("frontend/web/index.html");
    std::fs::copy(&page, staging.join("index.html"))
        .with_context(|| format!("copying {}", page.display()))?;
    if opts.out_dir.exists() {
        std::fs::remove_dir_all(&opts.out_dir)
            .with_context(|| format!("clearing {}", opts.out_dir.display()))?;
    }
    std::fs::rename(&staging, &opts.out_dir)?;

    let out_wasm = opts.out_dir.join(format!("{WASM_NAME}_bg.wasm"));
    let bytes = std::fs::read(&out_wasm)?;
    let gz = gzip_len(&bytes)?;
    println!(
        "xtask web: wrote {} ({}: {:.2} MB raw, {:.2} MB gzip -9)",
        opts.out_dir.display(),
        out_wasm.file_name().and_then(|n| n.to_str()).unwrap_or(""),
        bytes.len() as f64 / 1e6,
        gz as f64 / 1e6,
    );
    Ok(())
}

fn workspace_root() -> PathBuf {
    // xtask/ sits at the root of the workspace.
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Versions of `name` in a Cargo.lock text.
fn locked_versions<'a>(lock: &'a str, name: &str) -> Vec<&'a str> {
    let key = format!("name = \"{name}\"");
    let mut out = Vec::new();
    let mut lines = lock.lines();
    while let Some(line) = lines.next() {
        if line.trim() == key
            && let Some(v) = lines
                .next()
                .and_then(|l| l.trim().strip_prefix("version = "))
        {
            out.push(v.trim_matches('"'));
        }
    }
    out
}

/// The bindings generator must be exactly the version the wasm links against: the lockfile holds
/// both, so check them there rather than trusting a `cargo install`ed binary.
fn check_bindgen_pin(lock_path: &Path) -> Result<()> {
    let lock = std::fs::read_to_string(lock_path)
        .with_context(|| format!("reading {}", lock_path.display()))?;
    let runtime = locked_versions(&lock, "wasm-bindgen");
    let cli = locked_versions(&lock, "wasm-bindgen-cli-support");
    match (runtime.as_slice(), cli.as_slice()) {
        ([r], [c]) if r == c => Ok(()),
        _ => bail!(
            "Cargo.lock must hold one wasm-bindgen and the same wasm-bindgen-cli-support; \
             found {runtime:?} and {cli:?}"
        ),
    }
}

fn gzip_len(bytes: &[u8]) -> Result<usize> {
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    enc.write_all(bytes)?;
    Ok(enc.finish()?.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOCK: &str = r#"
[[package]]
name = "wasm-bindgen"
version = "0.2.130"

[[package]]
name = "wasm-bindgen-cli-support"
version = "0.2.130"
"#;

    #[test]
    fn finds_locked_versions() {
        assert_eq!(locked_versions(LOCK, "wasm-bindgen"), vec!["0.2.130"]);
        assert_eq!(
            locked_versions(LOCK, "wasm-bindgen-cli-support"),
            vec!["0.2.130"]
        );
        assert!(locked_versions(LOCK, "egui").is_empty());
    }

    #[test]
    fn the_real_lockfile_pins_matching_bindgen_versions() {
        check_bindgen_pin(&workspace_root().join("Cargo.lock")).unwrap();
    }

    #[test]
    fn a_mismatch_is_refused() {
        let dir = std::env::temp_dir().join(format!("xtask-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("Cargo.lock");
        std::fs::write(&p, LOCK.replacen("0.2.130", "0.2.129", 1)).unwrap();
        let err = check_bindgen_pin(&p).unwrap_err().to_string();
        assert!(err.contains("0.2.129"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn options() {
        let root = Path::new("/r");
        let o = parse_web(&[], root).unwrap();
        assert_eq!(
            (o.profile.as_str(), o.out_dir),
            ("web", PathBuf::from("/r/web-dist"))
        );
        let o = parse_web(
            &[
                "--profile".into(),
                "dev".into(),
                "--out".into(),
                "/x".into(),
            ],
            root,
        )
        .unwrap();
        assert_eq!(
            (o.profile.as_str(), o.out_dir),
            ("dev", PathBuf::from("/x"))
        );
        assert!(parse_web(&["--bogus".into()], root).is_err());
    }
}
