//! dcsposed: the pose daemon. Everything lives in the `dcspose_daemon` library.

fn main() -> std::process::ExitCode {
    dcspose_daemon::main()
}
