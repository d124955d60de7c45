fn main() -> std::process::ExitCode {
    evox::cli::main()
}
