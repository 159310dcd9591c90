//! The curvhop program, built inside the end-to-end test package.

fn main() -> std::process::ExitCode {
    curvhop_cli::run(std::env::args_os())
}
