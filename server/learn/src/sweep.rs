//! The one way the paper's sweeps run: a list of seeded tasks on a pool of worker threads, a
//! progress callback as each finishes, the results in task order.
//!
//! Every sweep of this crate (the experiments of Section 4, the representation, robustness,
//! selection, warm-start and reward-round sweeps) is a list of independent tasks, each seeded by
//! its own key. Collecting their results in task order, whichever worker finished first, makes a
//! sweep's numbers the same on any number of threads; that is the promise this module keeps, so
//! the runners need not each keep it their own way.
//!
//! ```
//! use attune_learn::sweep::Sweep;
//!
//! let sweep = Sweep::new("doc", 3).unwrap();
//! let squares = sweep.run(&[1u64, 2, 3, 4], |&n| n * n, &|| {});
//! assert_eq!(squares, [1, 4, 9, 16]);
//! let halves: Result<Vec<u64>, String> =
//!     sweep.try_run(&[2u64, 3, 4], |&n| if n % 2 == 0 { Ok(n / 2) } else { Err(format!("{n} is odd")) }, &|| {});
//! assert_eq!(halves.unwrap_err(), "3 is odd");
//! ```

use rayon::prelude::*;

/// The worker threads of a sweep could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start the worker threads: {0}")]
pub struct PoolError(#[from] rayon::ThreadPoolBuildError);

/// A pool of worker threads that runs a sweep's tasks; built once per sweep and used for each of
/// its phases (its state sets, then its tasks).
///
/// Its threads set flush-to-zero first ([`crate::enable_flush_to_zero`]): subnormal floats slow
/// the training kernels down many times over, and no result needs them.
#[derive(Debug)]
pub struct Sweep {
    pool: rayon::ThreadPool,
}

impl Sweep {
    /// A pool of `threads` workers (at least one), named `attune-{name}-{i}` in a debugger or
    /// `top`.
    pub fn new(name: &'static str, threads: usize) -> Result<Sweep, PoolError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(move |i| format!("attune-{name}-{i}"))
            .start_handler(|_| crate::ftz::enable_flush_to_zero())
            .build()?;
        Ok(Sweep { pool })
    }

    /// Runs `task` on every one of `tasks` on this pool: one result per task, in the order of
    /// `tasks`, the same on any number of threads. `progress` is called (from the workers) as
    /// each task finishes.
    pub fn run<T: Sync, R: Send>(
        &self,
        tasks: &[T],
        task: impl Fn(&T) -> R + Sync,
        progress: &(dyn Fn() + Sync),
    ) -> Vec<R> {
        self.pool.install(|| within(tasks, &task, progress))
    }

    /// [`Sweep::run`] for tasks that can fail: every result in task order, or the error of the
    /// first task (in task order, not in time) that failed, so the error is the same on any
    /// number of threads too.
    pub fn try_run<T: Sync, R: Send, E: Send>(
        &self,
        tasks: &[T],
        task: impl Fn(&T) -> Result<R, E> + Sync,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<R>, E> {
        self.run(tasks, task, progress).into_iter().collect()
    }
}

/// Runs `tasks` as [`Sweep::run`] does, on the pool of the task that calls it: for a task whose
/// own parts are independent (the scenarios of one state set, say), so that the workers steal
/// them too and no core idles while another finishes a long task. Outside a sweep it runs on
/// rayon's global pool.
pub fn within<T: Sync, R: Send>(tasks: &[T], task: impl Fn(&T) -> R + Sync, progress: &(dyn Fn() + Sync)) -> Vec<R> {
    tasks
        .par_iter()
        .map(|t| {
            let out = task(t);
            progress();
            out
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A task whose time depends on its key, so that workers finish out of order.
    fn uneven(&k: &u64) -> u64 {
        std::thread::sleep(std::time::Duration::from_millis((k * 7) % 5));
        k.wrapping_mul(0x9e37_79b9_7f4a_7c15)
    }

    #[test]
    fn results_are_in_task_order_on_any_number_of_threads() {
        let tasks: Vec<u64> = (0..40).collect();
        let one = Sweep::new("test", 1).unwrap().run(&tasks, uneven, &|| {});
        let four = Sweep::new("test", 4).unwrap().run(&tasks, uneven, &|| {});
        assert_eq!(one, four);
        assert_eq!(one, tasks.iter().map(|&k| k.wrapping_mul(0x9e37_79b9_7f4a_7c15)).collect::<Vec<_>>());
    }

    #[test]
    fn progress_is_called_once_per_task() {
        let done = AtomicUsize::new(0);
        let sweep = Sweep::new("test", 3).unwrap();
        sweep.run(&[1u64, 2, 3, 4, 5], uneven, &|| {
            done.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(done.load(Ordering::Relaxed), 5);
    }

    #[test]
    fn the_error_is_the_first_in_task_order() {
        let tasks: Vec<u64> = (0..30).collect();
        for threads in [1, 2, 5] {
            let r: Result<Vec<u64>, u64> = Sweep::new("test", threads).unwrap().try_run(
                &tasks,
                |&k| {
                    // later failures finish first
                    std::thread::sleep(std::time::Duration::from_millis(30u64.saturating_sub(k)));
                    if k % 7 == 3 { Err(k) } else { Ok(k) }
                },
                &|| {},
            );
            assert_eq!(r, Err(3), "on {threads} threads");
        }
    }

    #[test]
    fn workers_flush_subnormals_to_zero_and_nested_tasks_run_in_order() {
        let sweep = Sweep::new("test", 2).unwrap();
        let out = sweep.run(
            &[0u64, 1],
            |&k| within(&[k, k + 10, k + 20], |&j| (j, crate::flush_to_zero_enabled()), &|| {}),
            &|| {},
        );
        assert_eq!(out[0].iter().map(|p| p.0).collect::<Vec<_>>(), [0, 10, 20]);
        assert_eq!(out[1].iter().map(|p| p.0).collect::<Vec<_>>(), [1, 11, 21]);
        assert!(out.iter().flatten().all(|p| p.1));
    }
}
