//! Run-time choice of the instruction set the dense kernels are compiled for.
//!
//! The crate builds for the baseline x86-64 target (SSE2, no FMA) so that one binary runs on
//! every machine; the hot loops are stamped out again inside `#[target_feature]` functions for
//! AVX2+FMA and AVX-512 and the best one the CPU supports is picked once, here.

/// Instruction set a kernel call runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// Portable code, separate multiply and add.
    Portable,
    /// x86-64 AVX2 with fused multiply-add.
    Avx2Fma,
    /// x86-64 AVX-512F (with fused multiply-add).
    Avx512,
}

impl Isa {
    /// The best instruction set this CPU supports (cached by the standard library's detector).
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2Fma;
            }
        }
        Isa::Portable
    }

    /// The instruction set forced by the `HPM_ISA` environment variable (`portable`, `avx2`,
    /// `avx512`) when it is set and supported, else [`Isa::detect`]. Used by benchmarks to
    /// compare kernels.
    pub fn from_env_or_detect() -> Self {
        let wanted = match std::env::var("HPM_ISA").as_deref() {
            Ok("portable") => Isa::Portable,
            Ok("avx2") => Isa::Avx2Fma,
            Ok("avx512") => Isa::Avx512,
            _ => Self::detect(),
        };
        wanted.or_best_supported()
    }

    /// `self` if this CPU supports it, else the best instruction set it has.
    pub fn or_best_supported(self) -> Self {
        let best = Self::detect();
        if self.rank() <= best.rank() {
            self
        } else {
            best
        }
    }

    fn rank(self) -> u8 {
        match self {
            Isa::Portable => 0,
            Isa::Avx2Fma => 1,
            Isa::Avx512 => 2,
        }
    }
}
