//! Runs a whole command on a worker thread of a rayon pool instead of on the process's main thread.
//!
//! Every CPU kernel here (burn-flex's ops, the `gemm` crate, the generator's and the renderer's own host ops)
//! splits its work with rayon. Called from a thread outside the pool, each split is injected into the pool and the
//! caller sleeps on a lock until it is done: one futex wake-up and one sleep per kernel. A generator step launches
//! thousands of small kernels, and at the sizes of a PTI step on 2 cores that hand-off cost as much as the second
//! core gained (the tiny configuration ran as fast on one thread as on two). On a worker, a split is a local job
//! that the other workers steal, and the caller keeps working instead of sleeping. The pool takes its size from
//! `RAYON_NUM_THREADS` like rayon's global pool, and gives its threads the main thread's stack headroom.

/// Stack of each worker thread: the main thread's usual 8 MiB and more (the command runs on a worker now).
const WORKER_STACK_BYTES: usize = 64 << 20;

/// Runs `job` on a worker of a fresh rayon pool and returns its result; if the pool cannot start, runs it here.
pub fn run_on_pool<R: Send>(job: impl FnOnce() -> R + Send) -> R {
    match rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("avatarback-{i}"))
        .stack_size(WORKER_STACK_BYTES)
        .build()
    {
        Ok(pool) => pool.install(job),
        Err(_) => job(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_job_runs_on_a_pool_worker_and_parallel_splits_stay_in_that_pool() {
        let (on_worker, threads_seen) = run_on_pool(|| {
            let on_worker = rayon::current_thread_index().is_some();
            let threads_seen = rayon::join(rayon::current_thread_index, rayon::current_thread_index);
            (on_worker, threads_seen)
        });
        assert!(on_worker, "the job must run on a worker, not on the calling thread");
        assert!(threads_seen.0.is_some() && threads_seen.1.is_some(), "both halves of a join run on workers");
    }
}
