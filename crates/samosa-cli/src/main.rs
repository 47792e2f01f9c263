//! The `samosa` binary; the command line is the library's (`samosa_cli::main`).

fn main() -> std::process::ExitCode {
    // the program's allocator choice (see `keep_freed_memory`)
    sam2_nn::kernels::keep_freed_memory();
    samosa_cli::main()
}
