//! CPU features, detected once per process: the one place kernels ask which
//! instructions they may use, and [`multiversion!`](crate::multiversion), which
//! compiles a kernel body once per vector instruction set and dispatches on it.
//!
//! `SAMOSA_CPU` caps what is used, for testing the fallbacks on a machine that has
//! more: `generic`, `avx2`, `avx512`, `avx512bf16` or `amx` (the default: whatever
//! the CPU and the operating system support).

use std::sync::OnceLock;

/// Instruction-set levels the kernels are written for, in increasing order; each
/// level includes the ones below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum CpuLevel {
    /// Portable code (SSE2 on x86-64, NEON on aarch64 as the compiler sees fit).
    Generic,
    /// AVX2 and FMA.
    Avx2,
    /// AVX-512 F.
    Avx512,
    /// AVX-512 with the BF16 dot products (`vdpbf16ps`).
    Avx512Bf16,
    /// AMX tiles with bf16 (`tdpbf16ps`), tile data enabled by the kernel.
    Amx,
}

impl CpuLevel {
    /// The name `SAMOSA_CPU` takes.
    pub fn name(self) -> &'static str {
        match self {
            CpuLevel::Generic => "generic",
            CpuLevel::Avx2 => "avx2",
            CpuLevel::Avx512 => "avx512",
            CpuLevel::Avx512Bf16 => "avx512bf16",
            CpuLevel::Amx => "amx",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [
            CpuLevel::Generic,
            CpuLevel::Avx2,
            CpuLevel::Avx512,
            CpuLevel::Avx512Bf16,
            CpuLevel::Amx,
        ]
        .into_iter()
        .find(|l| l.name().eq_ignore_ascii_case(s.trim()))
    }
}

/// The level this process uses: what the CPU supports, capped by `SAMOSA_CPU`.
pub fn cpu_level() -> CpuLevel {
    static LEVEL: OnceLock<CpuLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let detected = detected_level();
        match std::env::var("SAMOSA_CPU")
            .ok()
            .as_deref()
            .map(CpuLevel::parse)
        {
            Some(Some(cap)) => detected.min(cap),
            _ => detected,
        }
    })
}

/// What the CPU (and the operating system) support, ignoring `SAMOSA_CPU`.
pub fn detected_level() -> CpuLevel {
    #[cfg(target_arch = "x86_64")]
    {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return CpuLevel::Generic;
        }
        if !std::is_x86_feature_detected!("avx512f") {
            return CpuLevel::Avx2;
        }
        if !std::is_x86_feature_detected!("avx512bf16") {
            return CpuLevel::Avx512;
        }
        if !amx::available() {
            return CpuLevel::Avx512Bf16;
        }
        CpuLevel::Amx
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        CpuLevel::Generic
    }
}

/// Makes glibc's `malloc` serve blocks up to 32 MB from its heap and never give
/// freed heap memory back to the system (unless `SAMOSA_MALLOC=system`). A
/// library does not change its process's allocator on its own: a program calls
/// this first thing in `main` (the `samosa` binary, the benches and examples do).
///
/// A frame allocates and frees the same large activations over and over; with
/// glibc's defaults many of them are fresh pages every time (mapped, faulted in and
/// zeroed by the kernel: ~10% of the image encoder's time at 1024²). The process
/// then keeps its peak heap size, which a tracker reaches on its first frames
/// anyway. Other C libraries are left alone.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static DONE: OnceLock<()> = OnceLock::new();
        DONE.get_or_init(|| {
            if std::env::var("SAMOSA_MALLOC").as_deref() == Ok("system") {
                return;
            }
            extern "C" {
                fn mallopt(param: i32, value: i32) -> i32;
            }
            const M_TRIM_THRESHOLD: i32 = -1;
            const M_MMAP_THRESHOLD: i32 = -3;
            // SAFETY: `mallopt` only changes glibc's allocation thresholds; both
            // values are within the documented ranges.
            unsafe {
                mallopt(M_MMAP_THRESHOLD, 32 << 20);
                mallopt(M_TRIM_THRESHOLD, i32::MAX);
            }
        });
    }
}

/// Asks Linux to back the whole 2 MB pages of a fresh output buffer of `bytes` at
/// `ptr` with transparent huge pages (`madvise(MADV_HUGEPAGE)`, for buffers of 4 MB
/// and more; nothing with `SAMOSA_MALLOC=system`). A large activation that glibc
/// maps afresh (above its 32 MB `mmap` threshold: the neck's 256² level is 67 MB)
/// is otherwise faulted in and zeroed 4 KB at a time on every frame: EdgeTAM's image
/// encoder took 229,000 page faults in 10 calls, 15% of its time. Advice only: where
/// huge pages are off, or the memory is already there, nothing changes.
pub(crate) fn advise_huge_pages(ptr: *mut u8, bytes: usize) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        const MADV_HUGEPAGE: i32 = 14;
        extern "C" {
            fn madvise(addr: *mut std::ffi::c_void, len: usize, advice: i32) -> i32;
        }
        static ENABLED: OnceLock<bool> = OnceLock::new();
        if bytes < 2 * HUGE
            || !*ENABLED.get_or_init(|| std::env::var("SAMOSA_MALLOC").as_deref() != Ok("system"))
        {
            return;
        }
        let start = (ptr as usize).next_multiple_of(HUGE);
        let end = (ptr as usize + bytes) / HUGE * HUGE;
        if end > start {
            // SAFETY: the range lies inside the caller's allocation (rounded inward to
            // whole huge pages); MADV_HUGEPAGE changes no contents and no mapping.
            unsafe { madvise(start as *mut std::ffi::c_void, end - start, MADV_HUGEPAGE) };
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (ptr, bytes);
}

/// This process's resident memory in MB, `(peak, now)` (`VmHWM`, `VmRSS` of
/// `/proc/self/status`; `None` where that file is not there or lacks them): what
/// benchmarks report to show that [`keep_freed_memory`] keeps a long run flat.
pub fn process_memory_mb() -> Option<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map(|kb| kb / 1024.0)
    };
    Some((field("VmHWM:")?, field("VmRSS:")?))
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod amx {
    //! AMX needs the CPU bits (CPUID.7.0:EDX AMX-TILE 24, AMX-BF16 22), the OS
    //! saving tile state (XCR0 bits 17 and 18) and, on Linux, the process asking for
    //! the tile data permission once (`arch_prctl(ARCH_REQ_XCOMP_PERM, 18)`).

    /// Whether AMX bf16 tiles may be used by this process (asks Linux once).
    pub(crate) fn available() -> bool {
        let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
        let cpu = leaf7.edx & (1 << 24) != 0 && leaf7.edx & (1 << 22) != 0;
        // leaf 1 ECX bit 27: whether XGETBV may be executed
        let osxsave = std::arch::x86_64::__cpuid(1).ecx & (1 << 27) != 0;
        if !cpu || !osxsave {
            return false;
        }
        // SAFETY: OSXSAVE is set, so XGETBV(0) is valid.
        let xcr0 = unsafe { std::arch::x86_64::_xgetbv(0) };
        if xcr0 & (0b11 << 17) != 0b11 << 17 {
            return false;
        }
        request_tile_permission()
    }

    #[cfg(target_os = "linux")]
    fn request_tile_permission() -> bool {
        const SYS_ARCH_PRCTL: i64 = 158;
        const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
        const XFEATURE_XTILEDATA: i64 = 18;
        let ret: i64;
        // SAFETY: the arch_prctl system call with these arguments only changes this
        // process's permitted extended states; it reads and writes no memory of ours.
        unsafe {
            std::arch::asm!(
                "syscall",
                inlateout("rax") SYS_ARCH_PRCTL => ret,
                in("rdi") ARCH_REQ_XCOMP_PERM,
                in("rsi") XFEATURE_XTILEDATA,
                lateout("rcx") _,
                lateout("r11") _,
                options(nostack),
            );
        }
        ret == 0
    }

    #[cfg(not(target_os = "linux"))]
    fn request_tile_permission() -> bool {
        false
    }
}

/// The vector instruction set an f32 kernel compiled by
/// [`multiversion!`](crate::multiversion) runs with.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VectorIsa {
    Generic,
    Avx2,
    Avx512,
}

/// [`cpu_level`] as the f32 kernels see it.
#[doc(hidden)]
#[inline]
pub fn vector_isa() -> VectorIsa {
    match cpu_level() {
        CpuLevel::Generic => VectorIsa::Generic,
        CpuLevel::Avx2 => VectorIsa::Avx2,
        _ => VectorIsa::Avx512,
    }
}

/// Defines a function whose body is written once as portable code and compiled
/// three times, for AVX-512F, for AVX2 + FMA and for the baseline target; each call
/// runs the best version [`cpu_level`] allows. The body should be plain loops over
/// slices (fixed-width lane arrays vectorize well): the compiler does the rest.
///
/// ```
/// sam2_nn::multiversion! {
///     /// Adds `b` to `a`.
///     pub fn add_assign(a: &mut [f32], b: &[f32]) {
///         a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
///     }
/// }
/// let mut a = [1.0, 2.0];
/// add_assign(&mut a, &[0.5, 0.5]);
/// assert_eq!(a, [1.5, 2.5]);
/// ```
#[macro_export]
macro_rules! multiversion {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$attr])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn portable($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            #[allow(clippy::too_many_arguments)]
            fn avx512($($arg: $ty),*) $(-> $ret)? { portable($($arg),*) }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx2($($arg: $ty),*) $(-> $ret)? { portable($($arg),*) }
            match $crate::kernels::cpu::vector_isa() {
                // SAFETY: `vector_isa` names an instruction set only where the CPU has it.
                #[cfg(target_arch = "x86_64")]
                $crate::kernels::cpu::VectorIsa::Avx512 => unsafe { avx512($($arg),*) },
                // SAFETY: as above.
                #[cfg(target_arch = "x86_64")]
                $crate::kernels::cpu::VectorIsa::Avx2 => unsafe { avx2($($arg),*) },
                _ => portable($($arg),*),
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_and_named() {
        assert!(CpuLevel::Generic < CpuLevel::Avx2 && CpuLevel::Avx512Bf16 < CpuLevel::Amx);
        for l in [CpuLevel::Generic, CpuLevel::Avx512, CpuLevel::Amx] {
            assert_eq!(CpuLevel::parse(l.name()), Some(l));
        }
        assert_eq!(CpuLevel::parse(" AVX2 "), Some(CpuLevel::Avx2));
        assert_eq!(CpuLevel::parse("sse9"), None);
        assert!(cpu_level() <= detected_level());
    }
}
