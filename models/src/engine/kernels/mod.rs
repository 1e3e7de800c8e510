//! The engine's numerical kernels: f32 matrix products ([`mod@f32`]), int8 matrix products
//! ([`int8`]) and the element-wise functions of the network ([`math`]), each compiled for the
//! instruction sets of [`Isa`] and chosen once at run time, so one binary runs on any x86-64
//! machine (and any other architecture through the portable path).
//!
//! Why our own kernels and not a GEMM crate: every product of this network is small
//! (`K <= 96`, `N <= 128`, a few hundred rows) and is fused with what comes around it
//! (quantising each activation row, dequantising, adding the bias); a general GEMM packs its
//! inputs per call and hands back a bare product, which at these sizes costs as much as the
//! arithmetic. The portable path is plain Rust with no architecture-specific code; the x86-64
//! paths are the same code compiled with `#[target_feature]`, plus explicit intrinsics for the
//! int8 dot products (`vpdpbusd` on AVX-512 VNNI, `vpmaddubsw` on 7-bit rows on AVX2).

pub mod f32;
pub mod int8;
pub mod math;

/// The instruction set the kernels run with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512 (F, BW, VL) with VNNI: 16-lane f32 FMA and `vpdpbusd` int8 dot products.
    Avx512Vnni,
    /// AVX2 with FMA: 8-lane f32 FMA, int8 through `vpmaddubsw` / `vpmaddwd`.
    Avx2,
    /// Plain Rust, no architecture-specific code.
    Portable,
}

impl Isa {
    /// The best instruction set this CPU has, detected at run time.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512vnni")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx512Vnni;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Every instruction set this CPU can run, best first (for tests that compare them).
    pub fn available() -> Vec<Isa> {
        let best = Isa::detect();
        [Isa::Avx512Vnni, Isa::Avx2, Isa::Portable].into_iter().filter(|isa| *isa as u8 >= best as u8).collect()
    }

    /// A short name for reports: `avx512-vnni`, `avx2`, `portable`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512Vnni => "avx512-vnni",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

/// Runs `$body` (code calling functions marked `#[inline(always)]`) compiled for the chosen
/// instruction set: the x86-64 variants get their target features, so the compiler vectorises
/// the same plain code for each. Inside `$body`, the constant `FMA` says whether fused
/// multiply-adds are single instructions (pass it on to [`math::madd`]), and `WIDE` whether
/// there are 32 vector registers of 16 lanes (AVX-512) rather than 16 of 8 or fewer.
macro_rules! dispatch {
    ($isa:expr, ( $($arg:ident : $ty:ty),* ) $body:block) => {{
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx512bw,avx512vl,fma")]
        fn avx512($($arg: $ty),*) {
            #[allow(dead_code)]
            const FMA: bool = true;
            #[allow(dead_code)]
            const WIDE: bool = true;
            $body
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn avx2($($arg: $ty),*) {
            #[allow(dead_code)]
            const FMA: bool = true;
            #[allow(dead_code)]
            const WIDE: bool = false;
            $body
        }
        fn portable($($arg: $ty),*) {
            #[allow(dead_code)]
            const FMA: bool = false;
            #[allow(dead_code)]
            const WIDE: bool = false;
            $body
        }
        match $isa {
            // SAFETY: `Isa::detect` chose these only where the CPU has the features.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512Vnni => unsafe { avx512($($arg),*) },
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { avx2($($arg),*) },
            _ => portable($($arg),*),
        }
    }};
}
pub(crate) use dispatch;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_detected_instruction_set_is_listed_first_and_portable_always_last() {
        let all = Isa::available();
        assert_eq!(all[0], Isa::detect());
        assert_eq!(*all.last().unwrap(), Isa::Portable);
    }
}
