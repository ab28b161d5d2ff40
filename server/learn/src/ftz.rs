//! Flush-to-zero and denormals-are-zero for the threads that train and evaluate.
//!
//! Late in training Adam's moments and decaying weights fall into the subnormal range, where x86
//! arithmetic is 10-100x slower; results are unaffected at these magnitudes. Every thread that
//! trains or evaluates calls [`enable_flush_to_zero`] first.

/// The FTZ (bit 15) and DAZ (bit 6) bits of MXCSR.
pub const FTZ_DAZ: u32 = 0x8040;

/// Sets FTZ and DAZ on the current thread (x86-64; a no-op elsewhere).
#[allow(unsafe_code)]
pub fn enable_flush_to_zero() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `stmxcsr` stores four bytes into `csr`, a live, aligned `u32` on this stack
    // frame, and `ldmxcsr` loads them back with only FTZ and DAZ (bits 15 and 6) added, which
    // make this thread's floats flush subnormals and unmask no exception; no other memory is
    // touched (the load only reads it: `readonly`) and neither pushes to the stack (`nostack`).
    unsafe {
        let mut csr: u32 = 0;
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
        csr |= FTZ_DAZ;
        std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly));
    }
}

/// Whether FTZ and DAZ are both set on the current thread (always `true` off x86-64).
#[allow(unsafe_code)]
pub fn flush_to_zero_enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let mut csr: u32 = 0;
        // SAFETY: `stmxcsr` stores four bytes into `csr`, a live, aligned `u32` on this stack
        // frame, and changes nothing else.
        unsafe { std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack)) };
        csr & FTZ_DAZ == FTZ_DAZ
    }
    #[cfg(not(target_arch = "x86_64"))]
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_both_bits_and_flushes_subnormals() {
        std::thread::spawn(|| {
            enable_flush_to_zero();
            assert!(flush_to_zero_enabled());
            let tiny = std::hint::black_box(f32::MIN_POSITIVE);
            // with FTZ a result below the normal range becomes zero
            assert_eq!(std::hint::black_box(tiny * 0.5), 0.0);
        })
        .join()
        .unwrap();
    }
}
