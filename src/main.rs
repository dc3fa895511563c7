fn main() -> std::process::ExitCode {
    swarmloc::cli::main()
}
