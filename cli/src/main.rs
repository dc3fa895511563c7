fn main() -> std::process::ExitCode {
    swarmloc_cli::main()
}
