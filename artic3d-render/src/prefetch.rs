//! Software prefetch: the rasterizer reads the face setups in depth order, from addresses
//! scattered over a few MB, so its band loop asks for the records it will need a little
//! ahead of time. The shaders do not prefetch: reading the setups in pixel order, they meet
//! the same faces from pixel to pixel, so the records are mostly in the cache already.

/// Asks the CPU to start loading `record` into its caches (a hint: it changes no value).
#[inline(always)]
pub(crate) fn prefetch_record<R>(record: &R) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let start = std::ptr::from_ref(record).cast::<i8>();
        // Every cache line the record touches: one per 64 bytes from its start, and its last
        // byte's (a record need not start on a line).
        let last = size_of::<R>().saturating_sub(1);
        for line in (0..size_of::<R>()).step_by(64).chain([last]) {
            // SAFETY: `_mm_prefetch` needs SSE, part of the x86-64 baseline every build
            // targets; a prefetch never faults and writes nothing, and the addresses lie inside
            // `record`, a live reference.
            #[allow(unsafe_code)]
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(line));
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = record;
}
