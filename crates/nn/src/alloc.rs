//! A caching global allocator for the large tensor buffers of training and inference.
//!
//! Why: a training step allocates and frees the same large buffers (activations and
//! gradients of megabytes each) every step. The system allocator returns blocks this large to
//! the kernel (`munmap`) and gets them back with fresh pages, so each step pays a page fault
//! and the kernel's zeroing for every page it touches: measured with `perf` on
//! `aoifusion bench train-step`, about a quarter of the step's CPU time. This cache keeps
//! freed blocks of 256 KiB or more (up to [`MAX_CACHED_BYTES`] in all) and hands them out again to a
//! request of the same size class and alignment, so a steady training loop stops faulting.
//! A large block is allocated at its size class ([`class_bytes`]: sizes rounded up to eight
//! classes per power of two, at most an eighth more), because training batches differ in
//! length (each draws its own number of context steps) and their buffers would otherwise
//! never meet a freed block of exactly their size. Smaller blocks and everything it does not
//! keep go to [`System`]. The numbers computed are unchanged: only where the bytes live
//! changes.
//!
//! The binary installs it with `#[global_allocator]`. It counts the allocations made
//! through it ([`allocations`]), which the benchmarks report.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Allocation calls (alloc, alloc_zeroed, realloc) through any [`BlockCache`].
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// Allocation calls made through the installed [`BlockCache`] so far (0 in a process that
/// does not install it, such as a test); differences between two calls count what ran
/// between them (every thread's).
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

fn count_allocation() {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
}

/// Blocks from this size up are cached, bytes.
pub const MIN_CACHED_BLOCK_BYTES: usize = 256 << 10;
/// Size classes per power of two of a cached block's size.
const CLASSES_PER_OCTAVE: u32 = 8;

/// The bytes a block of `size` bytes (at least [`MIN_CACHED_BLOCK_BYTES`]) is allocated
/// with: `size` rounded up to a multiple of 1/[`CLASSES_PER_OCTAVE`] of the power of two
/// below it.
pub fn class_bytes(size: usize) -> usize {
    let octave = usize::BITS - 1 - size.leading_zeros();
    let granule = 1usize << (octave - CLASSES_PER_OCTAVE.trailing_zeros());
    size.div_ceil(granule) * granule
}

/// The layout a large request is served with: its size class, the same alignment.
fn class_layout(layout: Layout) -> Layout {
    // a class beyond what a layout can hold (never in practice) serves the request as it is
    Layout::from_size_align(class_bytes(layout.size()), layout.align()).unwrap_or(layout)
}

/// Most bytes held in free cached blocks.
pub const MAX_CACHED_BYTES: usize = 2 << 30;
/// Most free blocks held.
const SLOTS: usize = 512;

/// A free block: address, size, alignment and when it was freed (for eviction).
#[derive(Clone, Copy)]
struct Slot {
    ptr: usize,
    size: usize,
    align: usize,
    freed_at: u64,
}

const EMPTY: Slot = Slot {
    ptr: 0,
    size: 0,
    align: 0,
    freed_at: 0,
};

struct Cache {
    slots: [Slot; SLOTS],
    cached_bytes: usize,
    clock: u64,
}

/// The caching allocator (see the module docs).
pub struct BlockCache {
    locked: AtomicBool,
    cache: UnsafeCell<Cache>,
}

// SAFETY: `cache` is only touched while `locked` is held (see `with_cache`).
unsafe impl Sync for BlockCache {}

impl Default for BlockCache {
    fn default() -> Self {
        Self::new()
    }
}

impl BlockCache {
    /// An empty cache.
    pub const fn new() -> Self {
        Self {
            locked: AtomicBool::new(false),
            cache: UnsafeCell::new(Cache {
                slots: [EMPTY; SLOTS],
                cached_bytes: 0,
                clock: 0,
            }),
        }
    }

    /// Runs `f` on the cache under a spin lock (held for a scan of a few hundred slots; it
    /// must not allocate).
    fn with_cache<R>(&self, f: impl FnOnce(&mut Cache) -> R) -> R {
        while self
            .locked
            .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            std::hint::spin_loop();
        }
        // SAFETY: the lock is held, so this is the only reference.
        let r = f(unsafe { &mut *self.cache.get() });
        self.locked.store(false, Ordering::Release);
        r
    }

    /// A cached block of exactly `layout` (a class layout), removed from the cache.
    fn take(&self, layout: Layout) -> Option<*mut u8> {
        self.with_cache(|c| {
            let i = c
                .slots
                .iter()
                .position(|s| s.ptr != 0 && s.size == layout.size() && s.align == layout.align())?;
            let s = std::mem::replace(&mut c.slots[i], EMPTY);
            c.cached_bytes -= s.size;
            Some(s.ptr as *mut u8)
        })
    }

    /// Keeps a freed block of `layout` (a class layout), evicting the oldest ones when the
    /// cache is full; returns the blocks to free now: those evicted (at most three), and this
    /// one when it still does not fit.
    fn put(&self, ptr: *mut u8, layout: Layout) -> [Option<Slot>; 4] {
        let block = Slot {
            ptr: ptr as usize,
            size: layout.size(),
            align: layout.align(),
            freed_at: 0,
        };
        let mut out = [None; 4];
        if block.size > MAX_CACHED_BYTES {
            out[0] = Some(block);
            return out;
        }
        self.with_cache(|c| {
            for n in 0..=3 {
                let full = c.cached_bytes + block.size > MAX_CACHED_BYTES
                    || c.slots.iter().all(|s| s.ptr != 0);
                if !full {
                    let free = c
                        .slots
                        .iter()
                        .position(|s| s.ptr == 0)
                        .expect("a free slot");
                    c.clock += 1;
                    c.slots[free] = Slot {
                        freed_at: c.clock,
                        ..block
                    };
                    c.cached_bytes += block.size;
                    return out;
                }
                if n == 3 {
                    break;
                }
                let oldest = (0..SLOTS)
                    .filter(|&i| c.slots[i].ptr != 0)
                    .min_by_key(|&i| c.slots[i].freed_at)
                    .expect("a full cache holds a block");
                let s = std::mem::replace(&mut c.slots[oldest], EMPTY);
                c.cached_bytes -= s.size;
                out[n] = Some(s);
            }
            out[3] = Some(block);
            out
        })
    }

    /// Bytes held in free cached blocks now.
    pub fn cached_bytes(&self) -> usize {
        self.with_cache(|c| c.cached_bytes)
    }

    /// Frees `s` with the system allocator.
    ///
    /// # Safety
    /// `s` must describe a block allocated by [`System`] and not in use.
    unsafe fn release(s: Slot) {
        // SAFETY: the caller's contract; size and alignment are the block's own.
        unsafe {
            System.dealloc(
                s.ptr as *mut u8,
                Layout::from_size_align_unchecked(s.size, s.align),
            )
        }
    }
}

unsafe impl GlobalAlloc for BlockCache {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        if layout.size() >= MIN_CACHED_BLOCK_BYTES {
            let class = class_layout(layout);
            if let Some(p) = self.take(class) {
                return p;
            }
            // SAFETY: a valid layout of at least the caller's size and its alignment.
            return unsafe { System.alloc(class) };
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        if layout.size() >= MIN_CACHED_BLOCK_BYTES {
            let class = class_layout(layout);
            if let Some(p) = self.take(class) {
                // SAFETY: the block has at least `layout.size()` bytes and is ours.
                unsafe { std::ptr::write_bytes(p, 0, layout.size()) };
                return p;
            }
            // SAFETY: a valid layout of at least the caller's size and its alignment.
            return unsafe { System.alloc_zeroed(class) };
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if layout.size() < MIN_CACHED_BLOCK_BYTES {
            // SAFETY: forwarded; small blocks always come from System.
            return unsafe { System.dealloc(ptr, layout) };
        }
        for s in self.put(ptr, class_layout(layout)).into_iter().flatten() {
            // SAFETY: every large block, cached or not, was allocated by System with its
            // class size and alignment, and the caller gave it up.
            unsafe { Self::release(s) };
        }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if layout.size() < MIN_CACHED_BLOCK_BYTES && new_size < MIN_CACHED_BLOCK_BYTES {
            count_allocation();
            // SAFETY: forwarded; both sizes stay in System's own range.
            return unsafe { System.realloc(ptr, layout, new_size) };
        }
        // SAFETY: the layout of the new block is valid (same alignment, a size the caller
        // asked for); the copy covers the smaller of the two sizes.
        unsafe {
            let new_layout = Layout::from_size_align_unchecked(new_size, layout.align());
            let new = self.alloc(new_layout);
            if !new.is_null() {
                std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                self.dealloc(ptr, layout);
            }
            new
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_freed_large_block_is_handed_out_again_for_its_class_and_alignment_only() {
        let cache = BlockCache::new();
        let big = Layout::from_size_align(3 << 20, 64).unwrap();
        unsafe {
            let p = cache.alloc(big);
            p.write(7);
            cache.dealloc(p, big);
            assert_eq!(cache.cached_bytes(), 3 << 20);
            // another size class does not get it
            let other = Layout::from_size_align(2 << 20, 64).unwrap();
            let q = cache.alloc(other);
            assert_ne!(q, p);
            cache.dealloc(q, other);
            // the same layout does, and zeroed requests see zeros
            let z = cache.alloc_zeroed(big);
            assert_eq!(z, p);
            assert!(std::slice::from_raw_parts(z, 3 << 20)
                .iter()
                .all(|&b| b == 0));
            assert_eq!(cache.cached_bytes(), 2 << 20);
            cache.dealloc(z, big);
            // small blocks are never cached
            let small = Layout::from_size_align(4096, 8).unwrap();
            let s = cache.alloc(small);
            cache.dealloc(s, small);
            assert_eq!(cache.cached_bytes(), 5 << 20);
        }
    }

    #[test]
    fn a_block_serves_requests_of_its_size_class() {
        // eight classes per power of two: 1 MiB, 1.125 MiB, ...
        assert_eq!(class_bytes(1 << 20), 1 << 20);
        assert_eq!(class_bytes((1 << 20) + 1), (1 << 20) + (128 << 10));
        assert_eq!(class_bytes(3 << 20), 3 << 20);
        for size in [MIN_CACHED_BLOCK_BYTES, 300_001, 7 << 20, 123_456_789] {
            let c = class_bytes(size);
            assert!(c >= size && c - size <= size / 8, "{size} {c}");
        }
        let cache = BlockCache::new();
        let a = Layout::from_size_align((1 << 20) + 1000, 64).unwrap();
        unsafe {
            let p = cache.alloc(a);
            // the whole class is usable
            p.add(class_bytes(a.size()) - 1).write(1);
            cache.dealloc(p, a);
            assert_eq!(cache.cached_bytes(), (1 << 20) + (128 << 10));
            // a request of another size in the same class gets the block, zeroed if asked
            let b = Layout::from_size_align((1 << 20) + 90_000, 64).unwrap();
            let q = cache.alloc_zeroed(b);
            assert_eq!(q, p);
            assert!(std::slice::from_raw_parts(q, b.size())
                .iter()
                .all(|&x| x == 0));
            cache.dealloc(q, b);
            // one in the next class does not
            let c = Layout::from_size_align((1 << 20) + (200 << 10), 64).unwrap();
            let r = cache.alloc(c);
            assert_ne!(r, p);
            cache.dealloc(r, c);
        }
    }

    #[test]
    fn the_cache_evicts_its_oldest_blocks_when_full_and_keeps_data_through_realloc() {
        let cache = BlockCache::new();
        unsafe {
            // more distinct blocks than slots: the cache stays within its slots
            let layouts: Vec<Layout> = (0..SLOTS + 10)
                .map(|i| Layout::from_size_align((1 << 20) + 64 * i, 16).unwrap())
                .collect();
            let ptrs: Vec<*mut u8> = layouts.iter().map(|&l| cache.alloc(l)).collect();
            for (&p, &l) in ptrs.iter().zip(&layouts) {
                cache.dealloc(p, l);
            }
            let held: usize = layouts[10..].iter().map(|l| class_bytes(l.size())).sum();
            assert_eq!(cache.cached_bytes(), held);
            // realloc across the threshold keeps the contents
            let l = Layout::from_size_align(1000, 8).unwrap();
            let p = cache.alloc(l);
            for i in 0..1000 {
                p.add(i).write((i % 251) as u8);
            }
            let q = cache.realloc(p, l, 2 << 20);
            assert!((0..1000).all(|i| q.add(i).read() == (i % 251) as u8));
            let r = cache.realloc(q, Layout::from_size_align(2 << 20, 8).unwrap(), 500);
            assert!((0..500).all(|i| r.add(i).read() == (i % 251) as u8));
            cache.dealloc(r, Layout::from_size_align(500, 8).unwrap());
        }
    }
}
