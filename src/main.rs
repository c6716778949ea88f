fn main() {
    // A closed stdout or stderr (`fastpt -V | head -1`) ends fastpt as it ends other Unix
    // tools, by SIGPIPE, not with a panic from println!: Rust ignores the signal by default.
    // SAFETY: at the start of main no other thread exists to race on the disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    std::process::exit(fastpt::cli::main());
}
