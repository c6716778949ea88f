//! The heap's policy while rendering. Every pass builds job lists and pixel targets, and every
//! render's end its image arrays, of a few MB each. By default glibc gives blocks that large
//! back to the kernel when they are freed (each is mapped on its own, or trimmed off the
//! heap's top), so the next pass faults the same pages in again. On the VMs measured a page
//! fault costs about 4 µs: a pass's bookkeeping took 12–18 ms, 5–9 ms with freed memory
//! kept, on the 1.3M-triangle sphere at 512².

/// From now on, keep freed memory for reuse: blocks below 64 MiB come from the heap, and up
/// to 256 MiB of free heap top stays mapped. Called once the scene is loaded and built, so
/// the load's own peak is unchanged (with these thresholds from the start, tobj's arrays,
/// which grow by doubling, raised a parse's peak from 339 to 413 MB).
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets two of glibc's thresholds; any value is valid.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 64 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
    }
}
