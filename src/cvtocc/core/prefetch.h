// Ordered parallel prefetch: worker threads produce items 0..n-1 of a sequence ahead of the consumer, which
// receives them strictly in order. At most `capacity` items are in flight or waiting, so memory is bounded.
// Items must be independent of scheduling (derive any randomness from the item index).
#pragma once

#include <condition_variable>
#include <exception>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

namespace cvtocc {

template <class T>
class OrderedPrefetcher {
 public:
  /// produce(i) makes item i of `count`. workers = 0 produces synchronously in next().
  OrderedPrefetcher(int64_t count, std::function<T(int64_t)> produce, int workers, int capacity)
      : count_(count), produce_(std::move(produce)), capacity_(std::max(capacity, 1)) {
    for (int w = 0; w < workers; ++w) threads_.emplace_back([this] { work(); });
  }
  ~OrderedPrefetcher() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : threads_) t.join();
  }
  OrderedPrefetcher(const OrderedPrefetcher&) = delete;
  OrderedPrefetcher& operator=(const OrderedPrefetcher&) = delete;

  /// The next item in order, or nothing at the end. Rethrows a worker's exception for that item.
  std::optional<T> next() {
    if (consumed_ >= count_) return std::nullopt;
    if (threads_.empty()) return produce_(consumed_++);
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return ready_.count(consumed_) > 0; });
    auto node = ready_.extract(consumed_);
    ++consumed_;
    lock.unlock();
    cv_.notify_all();
    if (node.mapped().error) std::rethrow_exception(node.mapped().error);
    return std::move(*node.mapped().value);
  }

 private:
  struct Slot {
    std::optional<T> value;
    std::exception_ptr error;
  };
  void work() {
    while (true) {
      int64_t i;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [this] { return stop_ || (issued_ < count_ && issued_ < consumed_ + capacity_); });
        if (stop_) return;
        i = issued_++;
      }
      Slot slot;
      try {
        slot.value = produce_(i);
      } catch (...) {
        slot.error = std::current_exception();
      }
      {
        std::lock_guard<std::mutex> lock(mu_);
        ready_.emplace(i, std::move(slot));
      }
      cv_.notify_all();
    }
  }

  const int64_t count_;
  std::function<T(int64_t)> produce_;
  const int64_t capacity_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::map<int64_t, Slot> ready_;
  int64_t issued_ = 0;
  int64_t consumed_ = 0;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace cvtocc
