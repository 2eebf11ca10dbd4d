//! `sea`: parse the command line and run (see `sea --help`).

fn main() -> std::process::ExitCode {
    sea::cli::main()
}
