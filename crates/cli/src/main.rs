//! The `curvhop` program.

fn main() -> std::process::ExitCode {
    curvhop_cli::run(std::env::args_os())
}
