//! Kernels compiled in parallel, for drivers that compile at the first dispatch.
//!
//! lavapipe turns a compute pipeline into machine code when it is first dispatched, on the
//! thread that submits, one kernel after another; a cold render spends most of its start
//! there (docs/benchmarks.md, "Cold start"). It keeps the code in Mesa's shader cache,
//! which every device of the process reads. So a second `VkDevice` on a thread of its own
//! can compile some kernels while the main device compiles the others: each warmed
//! kernel is dispatched there once, with no work, and its first dispatch on the main
//! device waits for that and then finds the code in the cache. If anything fails on the
//! second device, or the cache misses, the main device compiles the kernel itself, as
//! without the warm-up: only the time changes.

use super::{Bind, BindingKind, Buffer, Context, ContextOptions, DeviceChoice, Kernel, Recording};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// Set once the warm-up of a kernel has ended, however it ended.
#[derive(Default)]
pub(super) struct Ready {
    done: Mutex<bool>,
    ended: Condvar,
}

impl Ready {
    fn set(&self) {
        *self.done.lock().unwrap_or_else(|e| e.into_inner()) = true;
        self.ended.notify_all();
    }

    pub(super) fn wait(&self) {
        let mut done = self.done.lock().unwrap_or_else(|e| e.into_inner());
        while !*done {
            done = self.ended.wait(done).unwrap_or_else(|e| e.into_inner());
        }
    }
}

/// Sets every kernel's `Ready` when the warm-up thread ends, by any path.
struct SetAll(Vec<Arc<Ready>>);

impl Drop for SetAll {
    fn drop(&mut self) {
        self.0.iter().for_each(|r| r.set());
    }
}

/// The warm-up thread; dropping it waits for the thread to end.
pub struct Warmup {
    thread: Option<JoinHandle<()>>,
}

impl Drop for Warmup {
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The major version of Mesa in a driver string ("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)").
pub fn mesa_major(driver: &str) -> Option<u32> {
    let after = &driver[driver.find("Mesa ")? + 5..];
    after.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// Whether a warm-up can shorten first dispatches on `ctx`'s device: lavapipe (which
/// compiles at the first dispatch) of Mesa 24 or later (Mesa 22.3 was seen to crash with
/// two devices driven at once), Mesa's shader cache on (the code reaches the main device
/// through it), more than one CPU core, and `RAYWAVE_PARALLEL_COMPILE` not `0`.
pub fn warm_up_helps(ctx: &Context) -> bool {
    let info = ctx.info();
    let off = |var: &str| std::env::var(var).is_ok_and(|v| matches!(v.trim(), "0" | "false" | "no"));
    let cache_off = std::env::var("MESA_SHADER_CACHE_DISABLE").is_ok_and(|v| matches!(v.trim(), "1" | "true" | "yes"));
    info.is_cpu()
        && info.is_lavapipe()
        && mesa_major(&info.driver).is_some_and(|v| v >= 24)
        && !cache_off
        && !off("RAYWAVE_PARALLEL_COMPILE")
        && std::thread::available_parallelism().is_ok_and(|n| n.get() > 1)
}

/// Compile `kernels`, in this order, on a second device of `ctx`'s physical device, on a
/// thread: each is created there and dispatched once as one workgroup with push
/// constants of zeros, which must do nothing (raywave's kernels return for threads at or
/// past `count`, the first push-constant word). Each kernel's first dispatch on `ctx`
/// waits for its turn here to end. Kernels that already ran, or that bind an
/// acceleration structure, are left out.
pub fn warm_up(ctx: &Context, kernels: &[&Kernel]) -> Warmup {
    struct Source {
        name: String,
        spirv: Arc<[u32]>,
        entry: String,
        bindings: Vec<BindingKind>,
        push_bytes: u32,
        workgroup_size: u32,
        ready: Arc<Ready>,
    }
    let mut sources = Vec::new();
    for k in kernels {
        if k.first_dispatch().is_some() || k.bindings.contains(&BindingKind::AccelerationStructure) {
            continue;
        }
        let ready = Arc::new(Ready::default());
        if k.warming.set(ready.clone()).is_err() {
            continue; // warmed already
        }
        sources.push(Source {
            name: k.name.clone(),
            spirv: k.spirv.clone(),
            entry: k.entry.clone(),
            bindings: k.bindings.clone(),
            push_bytes: k.push_bytes,
            workgroup_size: k.workgroup_size,
            ready,
        });
    }
    let guard = SetAll(sources.iter().map(|s| s.ready.clone()).collect());
    if sources.is_empty() {
        return Warmup { thread: None };
    }
    let options =
        ContextOptions { device: DeviceChoice::Index(ctx.info().index), validation: Some(false), ..Default::default() };
    let thread = std::thread::Builder::new().name("raywave-warm-up".into()).spawn(move || {
        let _guard = guard;
        let Ok(helper) = Context::new(&options) else { return };
        let Ok(dummy) = Buffer::<u32>::new(&helper, 4, "warm-up binding") else { return };
        for s in sources {
            let compiled =
                Kernel::new(&helper, &s.name, &s.spirv, &s.entry, &s.bindings, s.push_bytes, s.workgroup_size)
                    .and_then(|kernel| {
                        let buffers: Vec<&dyn Bind> = vec![&dummy; s.bindings.len()];
                        let mut rec = Recording::new(&helper)?;
                        rec.dispatch_bytes(&kernel, &buffers, &vec![0u8; s.push_bytes as usize], 1)?;
                        rec.submit()
                    });
            // A failure here only means the main device compiles the kernel itself.
            let _ = compiled;
            s.ready.set();
        }
    });
    // A thread that could not start leaves every kernel to the main device (the guard,
    // moved into the closure, is dropped with it and sets them all).
    Warmup { thread: thread.ok() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_is_released_however_the_thread_ends() {
        let readies: Vec<Arc<Ready>> = (0..3).map(|_| Arc::new(Ready::default())).collect();
        let guard = SetAll(readies.clone());
        let thread = std::thread::spawn(move || {
            let _guard = guard;
            panic!("the warm-up thread fails");
        });
        assert!(thread.join().is_err());
        for r in &readies {
            r.wait(); // returns: set on the way out
        }
    }

    #[test]
    fn mesa_versions_from_driver_strings() {
        assert_eq!(mesa_major("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)"), Some(25));
        assert_eq!(mesa_major("Mesa 22.3.6 (LLVM 15.0.6)"), Some(22));
        assert_eq!(mesa_major("NVIDIA 550.54"), None);
        assert_eq!(mesa_major("Mesa"), None);
    }

    #[test]
    fn a_wait_returns_once_set() {
        let ready = Arc::new(Ready::default());
        let setter = ready.clone();
        let thread = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(20));
            setter.set();
        });
        ready.wait();
        assert!(*ready.done.lock().unwrap());
        thread.join().unwrap();
    }
}
