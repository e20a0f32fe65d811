//! `pneumarm`: thin entry point; everything lives in the library so tests can drive it.

fn main() -> std::process::ExitCode {
    pneumarm_server::cli::main()
}
