//! Flush-to-zero for the calling thread's floating point.
//!
//! Subnormal floats (below 1.2e-38 in magnitude) take a slow microcode path on x86: each
//! operation on one costs tens to hundreds of cycles. A network trained with weight decay
//! carries thousands of them, and activations can become subnormal too; on the control thread
//! that turned a 60 us PWP forward into 130 us. Setting FTZ (results flush to zero) and DAZ
//! (inputs read as zero) makes every such operation as fast as any other, at the cost of
//! numbers no physical quantity in the loop comes near.

/// Sets flush-to-zero and denormals-are-zero for the calling thread. Returns whether the
/// platform supports it (x86_64: MXCSR FTZ and DAZ; aarch64: FPCR FZ); elsewhere it does
/// nothing and returns false.
pub fn flush_denormals() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        const FTZ: u32 = 1 << 15;
        const DAZ: u32 = 1 << 6;
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr/ldmxcsr only read and write the thread's SSE control register; the
        // bits set are the architecture's FTZ and DAZ flags, valid on every x86_64 CPU.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
            csr |= FTZ | DAZ;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack));
        }
        true
    }
    #[cfg(target_arch = "aarch64")]
    {
        const FZ: u64 = 1 << 24;
        // SAFETY: reads and writes the thread's floating-point control register, setting only
        // the architecture's flush-to-zero bit.
        unsafe {
            let mut fpcr: u64;
            std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack));
            fpcr |= FZ;
            std::arch::asm!("msr fpcr, {}", in(reg) fpcr, options(nomem, nostack));
        }
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subnormals_become_zero_on_the_flushed_thread_only() {
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        let half = std::hint::black_box(0.5f32);
        std::thread::spawn(move || {
            assert!(
                (tiny * half).is_subnormal(),
                "before: an ordinary thread keeps them"
            );
            if flush_denormals() {
                assert_eq!(tiny * half, 0.0, "after: flushed to zero");
            }
        })
        .join()
        .unwrap();
        assert!((tiny * half).is_subnormal(), "other threads are untouched");
    }
}
