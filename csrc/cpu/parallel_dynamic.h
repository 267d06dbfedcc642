// Row-parallel loops that hand out rows one at a time from a shared counter.
//
// at::parallel_for splits a range into one fixed chunk per thread. On a shared machine a
// thread that is descheduled for a while then holds up the whole op: with 2 threads the op
// waits for the slower half (Correlation1D's forward varied 5.5-9 ms run to run for that
// reason). Taking rows from a counter lets the other threads absorb the delay. Every task
// writes only its own output rows, so the result does not depend on which thread ran it.
#pragma once

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstdint>

#include "cpu/stream_store.h"

namespace crl {

// Runs work(task) for every task in [0, total) where `work = make_worker()` is created once
// per thread (it owns that thread's buffers).
template <typename MakeWorker>
void parallel_dynamic(int64_t total, const MakeWorker& make_worker) {
  if (total <= 0) return;
  std::atomic<int64_t> next{0};
  const int64_t threads = std::min<int64_t>(at::get_num_threads(), total);
  at::parallel_for(0, threads, 1, [&](int64_t, int64_t) {
    auto work = make_worker();
    for (int64_t task = next++; task < total; task = next++) work(task);
    stream_fence();  // the kernels' streaming stores are visible once the op returns
  });
}

}  // namespace crl
