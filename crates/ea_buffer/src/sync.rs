//! The atomics of the slot protocol, swapped for loom's when the crate is built with
//! `RUSTFLAGS="--cfg loom"` so that the model tests in `tests/loom.rs` explore every interleaving.

#[cfg(loom)]
pub(crate) use loom::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};
#[cfg(not(loom))]
pub(crate) use std::sync::atomic::{fence, AtomicU32, AtomicU64, Ordering};

/// One step of a wait loop: a CPU hint first, then yielding the thread (under loom: yielding, so
/// that the model checker can schedule the thread being waited for).
#[inline]
pub(crate) fn spin(round: &mut u32) {
    #[cfg(loom)]
    {
        let _ = round;
        loom::thread::yield_now();
    }
    #[cfg(not(loom))]
    {
        if *round < 64 {
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
        }
        *round = round.saturating_add(1);
    }
}

/// A value alone on its cache lines (two 64-byte lines, as adjacent-line prefetchers pair them).
#[repr(align(128))]
#[derive(Debug)]
pub(crate) struct Padded<T>(pub T);

impl<T> std::ops::Deref for Padded<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// A zero-initialised, fixed-size array of atomics. On Linux, arrays of 2 MiB or more are
/// mapped directly (anonymous, untouched, 2 MiB-aligned) and advised to use transparent huge
/// pages: uniform random sampling touches one cache line per field per row anywhere in
/// hundreds of MiB, and with 4 KiB pages nearly every one of those loads also misses the TLB.
#[cfg(not(loom))]
pub(crate) struct Col<T> {
    ptr: std::ptr::NonNull<T>,
    len: usize,
    /// How it was allocated: by the global allocator (`layout`) or mapped (`map_base`, `map_len`).
    alloc: ColAlloc,
}

#[cfg(not(loom))]
enum ColAlloc {
    None,
    Heap(std::alloc::Layout),
    #[cfg(target_os = "linux")]
    Map {
        base: *mut libc::c_void,
        len: usize,
    },
}

// SAFETY: `Col<T>` owns its elements like a `Box<[T]>`.
#[cfg(not(loom))]
unsafe impl<T: Send> Send for Col<T> {}
#[cfg(not(loom))]
unsafe impl<T: Sync> Sync for Col<T> {}

#[cfg(not(loom))]
impl<T> std::ops::Deref for Col<T> {
    type Target = [T];
    #[inline]
    fn deref(&self) -> &[T] {
        // SAFETY: `ptr` points to `len` initialised (zeroed) elements for our lifetime.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

#[cfg(not(loom))]
impl<T> std::fmt::Debug for Col<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Col[{}]", self.len)
    }
}

#[cfg(not(loom))]
impl<T> Drop for Col<T> {
    fn drop(&mut self) {
        match self.alloc {
            ColAlloc::None => {}
            // SAFETY: allocated in `zeroed_col` with this layout; atomics need no drop.
            ColAlloc::Heap(layout) => unsafe {
                std::alloc::dealloc(self.ptr.as_ptr() as *mut u8, layout)
            },
            #[cfg(target_os = "linux")]
            // SAFETY: mapped in `zeroed_col` with this base and length.
            ColAlloc::Map { base, len } => unsafe {
                libc::munmap(base, len);
            },
        }
    }
}

/// Marker for the atomic integer types whose all-zero bit pattern is a valid zero value.
///
/// # Safety
/// Implement it only for types for which all-zero memory is a valid, initialised value
/// ([`zeroed_col`] hands out such memory without writing it).
#[cfg(not(loom))]
pub(crate) unsafe trait ZeroValid {}
#[cfg(not(loom))]
unsafe impl ZeroValid for AtomicU32 {}
#[cfg(not(loom))]
unsafe impl ZeroValid for AtomicU64 {}

#[cfg(not(loom))]
pub(crate) fn zeroed_col<T: ZeroValid>(len: usize) -> Col<T> {
    const HUGE: usize = 2 << 20;
    let bytes = len
        .checked_mul(std::mem::size_of::<T>())
        .expect("column size overflows");
    if bytes == 0 {
        return Col {
            ptr: std::ptr::NonNull::dangling(),
            len,
            alloc: ColAlloc::None,
        };
    }
    #[cfg(target_os = "linux")]
    if bytes >= HUGE {
        let map_len = bytes + HUGE;
        // SAFETY: an anonymous private mapping; checked for failure below.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                map_len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if base != libc::MAP_FAILED {
            let aligned = (base as usize).div_ceil(HUGE) * HUGE;
            // Advice only: where THP is disabled this just leaves 4 KiB pages.
            // SAFETY: `aligned .. aligned + bytes` lies inside our fresh mapping.
            unsafe {
                libc::madvise(aligned as *mut libc::c_void, bytes, libc::MADV_HUGEPAGE);
            }
            return Col {
                ptr: std::ptr::NonNull::new(aligned as *mut T).expect("mmap returned null"),
                len,
                alloc: ColAlloc::Map { base, len: map_len },
            };
        }
    }
    let layout = std::alloc::Layout::from_size_align(bytes, std::mem::align_of::<T>().max(64))
        .expect("column layout");
    // SAFETY: non-zero size; zeroed memory is a valid array of `T: ZeroValid`.
    let raw = unsafe { std::alloc::alloc_zeroed(layout) };
    let Some(ptr) = std::ptr::NonNull::new(raw as *mut T) else {
        std::alloc::handle_alloc_error(layout)
    };
    Col {
        ptr,
        len,
        alloc: ColAlloc::Heap(layout),
    }
}

#[cfg(loom)]
pub(crate) type Col<T> = Box<[T]>;

#[cfg(loom)]
pub(crate) fn zeroed_col<T: LoomNew>(len: usize) -> Col<T> {
    (0..len).map(|_| T::zero()).collect()
}

#[cfg(loom)]
pub(crate) trait LoomNew {
    fn zero() -> Self;
}
#[cfg(loom)]
impl LoomNew for AtomicU32 {
    fn zero() -> Self {
        AtomicU32::new(0)
    }
}
#[cfg(loom)]
impl LoomNew for AtomicU64 {
    fn zero() -> Self {
        AtomicU64::new(0)
    }
}

/// Prefetches the cache lines of `items` (a no-op off x86-64).
#[inline(always)]
pub(crate) fn prefetch_range<T>(items: &[T]) {
    #[cfg(all(target_arch = "x86_64", not(loom)))]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        if items.is_empty() {
            return;
        }
        let first = items.as_ptr() as usize;
        let last = first + std::mem::size_of_val(items) - 1;
        let mut line = first & !63;
        while line <= last {
            // SAFETY: prefetching is a hint and never faults; the lines belong to `items`.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(line as *const i8) };
            line += 64;
        }
    }
    #[cfg(not(all(target_arch = "x86_64", not(loom))))]
    let _ = items;
}
