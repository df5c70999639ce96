//! `dcspose-bridge`: see the library's docs; `main` only runs [`dcspose_bridge::cli`].

fn main() -> std::process::ExitCode {
    dcspose_bridge::cli::main()
}
