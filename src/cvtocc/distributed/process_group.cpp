#include "cvtocc/distributed/process_group.h"

#include <cstdlib>

#include <torch/torch.h>

#include <spdlog/spdlog.h>

#include "cvtocc/core/error.h"

#if defined(CVTOCC_WITH_GLOO)
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif
#if defined(CVTOCC_WITH_GLOO) && defined(USE_C10D_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

namespace cvtocc {

namespace {

std::optional<long> env_int(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return std::nullopt;
  char* end = nullptr;
  const long n = std::strtol(v, &end, 10);
  if (*end != '\0') throw usage_error("environment variable ", name, "='", v, "' is not an integer");
  return n;
}

}  // namespace

std::optional<DistributedEnv> distributed_env_from_environment() {
  const auto world = env_int("WORLD_SIZE");
  if (!world) return std::nullopt;
  DistributedEnv e;
  e.world_size = static_cast<int>(*world);
  if (e.world_size < 1) throw usage_error("environment variable WORLD_SIZE=", *world, " must be >= 1");
  const auto rank = env_int("RANK");
  if (!rank && e.world_size > 1) throw usage_error("WORLD_SIZE=", e.world_size, " is set but RANK is not");
  e.rank = static_cast<int>(rank.value_or(0));
  if (e.rank < 0 || e.rank >= e.world_size) {
    throw usage_error("environment variable RANK=", e.rank, " is outside [0, WORLD_SIZE=", e.world_size, ")");
  }
  e.local_rank = static_cast<int>(env_int("LOCAL_RANK").value_or(e.rank));
  if (e.local_rank < 0) throw usage_error("environment variable LOCAL_RANK=", e.local_rank, " must be >= 0");
  if (const char* addr = std::getenv("MASTER_ADDR"); addr && *addr) e.master_addr = addr;
  e.master_port = static_cast<int>(env_int("MASTER_PORT").value_or(29500));
  if (e.master_port < 1 || e.master_port > 65535) {
    throw usage_error("environment variable MASTER_PORT=", e.master_port, " is not a port (1..65535)");
  }
  return e;
}

bool distributed_available() {
#if defined(CVTOCC_WITH_GLOO)
  return true;
#else
  return false;
#endif
}

struct Communicator::Impl {
#if defined(CVTOCC_WITH_GLOO)
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
#if defined(USE_C10D_NCCL)
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
  // The Work of a collective on whichever group the device uses.
  template <class F>
  c10::intrusive_ptr<c10d::Work> run(F&& f) {
#if defined(USE_C10D_NCCL)
    if (nccl) return f(*nccl);
#endif
    return f(*gloo);
  }
#endif
};

struct PendingCollective::Impl {
#if defined(CVTOCC_WITH_GLOO)
  c10::intrusive_ptr<c10d::Work> work;
#endif
  std::vector<torch::Tensor> tensors;  // kept alive until the collective is done
  std::string what, where;
  int rank = 0, size = 1;
  double* comm_seconds = nullptr;
};

PendingCollective::PendingCollective() = default;
PendingCollective::~PendingCollective() = default;
PendingCollective::PendingCollective(PendingCollective&&) noexcept = default;
PendingCollective& PendingCollective::operator=(PendingCollective&&) noexcept = default;

Communicator::Communicator() = default;
Communicator::~Communicator() = default;

Communicator::Communicator(const DistributedEnv& env, const c10::Device& device, std::chrono::milliseconds timeout)
    : rank_(env.rank), size_(env.world_size), device_(device) {
  if (size_ == 1) return;
  where_ = env.master_addr + ":" + std::to_string(env.master_port);
  const double wait_s = static_cast<double>(timeout.count()) / 1000.0;
  // A failure before the timeout is not a wait that ran out (a port in use, a name that does not resolve, an
  // interface that does not exist): then the library's reason, its first line, is the line's.
  const auto started = std::chrono::steady_clock::now();
  const auto early = [&](const std::exception& e) -> std::string {
    const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    std::string first = e.what();
    if (waited >= 0.9 * wait_s || first.find("timed out") != std::string::npos ||
        first.find("imeout") != std::string::npos) {
      return {};  // the wait ran out (the library's clock and ours may differ by a connect attempt)
    }
    first = first.substr(0, first.find('\n'));
    if (first.size() > 200) first = first.substr(0, 200) + " ...";
    return first;
  };
#if defined(CVTOCC_WITH_GLOO)
  impl_ = std::make_unique<Impl>();
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(env.master_port);
    so.isServer = rank_ == 0;
    so.numWorkers = size_;
    so.waitWorkers = true;
    so.timeout = timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, so);
  } catch (const std::exception& e) {
    // The library's text (a stack of c10d frames) goes to the debug log; the line says what was waited for.
    spdlog::debug("rank {} of {}: the rendezvous at {} failed: {}", rank_, size_, where_, e.what());
    if (const std::string why = early(e); !why.empty()) {
      throw input_error("rank ", rank_, " of ", size_, ": the rendezvous store at ", where_, " failed (", why, ")");
    }
    if (rank_ == 0) {
      throw input_error("rank 0 of ", size_, ": waited ", wait_s, " s at ", where_, " for the other ", size_ - 1,
                        " rank", size_ > 2 ? "s" : "", " to join; not all did (are they started, with MASTER_ADDR and "
                        "MASTER_PORT naming this machine and port? --log-level debug tells more)");
    }
    throw input_error("rank ", rank_, " of ", size_, ": cannot reach the rendezvous store at ", where_, " within ",
                      wait_s, " s (is rank 0 running there, and the port open? --log-level debug tells more)");
  }
  try {
    if (device.is_cuda()) {
#if defined(USE_C10D_NCCL)
      auto o = c10d::ProcessGroupNCCL::Options::create();
      o->timeout = timeout;
      impl_->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, rank_, size_, o);
      backend_ = "nccl";
#else
      throw usage_error("this LibTorch has no NCCL: data-parallel training on CUDA needs a LibTorch built with it");
#endif
    } else {
      auto o = c10d::ProcessGroupGloo::Options::create(timeout);
      const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
      if (ifname && *ifname) {
        o->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
      } else if (env.master_addr == "127.0.0.1" || env.master_addr == "localhost") {
        o->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
      } else {
        o->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      }
      o->threads = 2;
      impl_->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, rank_, size_, o);
      backend_ = "gloo";
    }
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    spdlog::debug("rank {} of {}: forming the process group at {} failed: {}", rank_, size_, where_, e.what());
    if (const std::string why = early(e); !why.empty()) {
      throw input_error("rank ", rank_, " of ", size_, ": cannot form the process group of the store at ", where_, " (",
                        why, ")");
    }
    throw input_error("rank ", rank_, " of ", size_, ": waited ", wait_s, " s at ", where_, " for the other ", size_ - 1,
                      " rank", size_ > 2 ? "s" : "", " to join; not all did (are they started, with the same "
                      "MASTER_ADDR, MASTER_PORT and WORLD_SIZE? --log-level debug tells more)");
  }
#else
  (void)timeout;
  throw usage_error("WORLD_SIZE=", size_, ": this cvtocc was built without c10d's Gloo (install libgloo-dev and "
                    "rebuild, or run one process)");
#endif
}

namespace {
using Clock = std::chrono::steady_clock;
std::string one_line(std::string s) {
  for (char& c : s) {
    if (c == '\n') c = ' ';
  }
  return s.size() > 300 ? s.substr(0, 300) + " ..." : s;
}

// Runs `body` (a collective launched and waited for, or a wait), adds its wall time to `seconds`, and turns
// c10d's failure into our one line naming the rank and the collective.
template <class F>
void timed_collective(int rank, int size, const std::string& what, const std::string& where, double* seconds,
                      F&& body) {
  const auto t0 = Clock::now();
  try {
    body();
  } catch (const std::exception& e) {
    spdlog::debug("rank {} of {}: {} failed: {}", rank, size, what, one_line(e.what()));
    throw input_error("rank ", rank, " of ", size, ": ", what, " failed: another rank died or timed out (the group of ",
                      where, ", after ",
                      static_cast<long long>(std::chrono::duration<double>(Clock::now() - t0).count()),
                      " s; --log-level debug tells more)");
  }
  if (seconds) *seconds += std::chrono::duration<double>(Clock::now() - t0).count();
}

#if defined(CVTOCC_WITH_GLOO)
// One collective per tensor, `launch(one)` with `one` holding that tensor as c10d takes them; all launched, then
// all waited for.
template <class Launch>
void launch_each_then_wait(std::vector<torch::Tensor>& tensors, Launch&& launch) {
  std::vector<c10::intrusive_ptr<c10d::Work>> work;
  for (auto& t : tensors) {
    std::vector<torch::Tensor> one{t};
    work.push_back(launch(one));
  }
  for (auto& w : work) w->wait();
}
#endif
}  // namespace

void Communicator::all_reduce_sum(std::vector<torch::Tensor>& tensors, const std::string& what) {
  if (size_ == 1 || tensors.empty()) return;
#if defined(CVTOCC_WITH_GLOO)
  timed_collective(rank_, size_, what, where_, &comm_seconds_, [&] {
    launch_each_then_wait(tensors, [&](std::vector<torch::Tensor>& one) {
      return impl_->run([&](auto& pg) { return pg.allreduce(one, c10d::AllreduceOptions()); });
    });
  });
#else
  (void)what;
#endif
}

PendingCollective Communicator::all_reduce_sum_async(torch::Tensor& tensor, const std::string& what) {
  PendingCollective p;
  if (size_ == 1) return p;
#if defined(CVTOCC_WITH_GLOO)
  p.impl_ = std::make_unique<PendingCollective::Impl>();
  p.impl_->tensors = {tensor};
  p.impl_->what = what;
  p.impl_->where = where_;
  p.impl_->rank = rank_;
  p.impl_->size = size_;
  p.impl_->comm_seconds = &comm_seconds_;
  timed_collective(rank_, size_, what, where_, nullptr, [&] {
    auto& ts = p.impl_->tensors;
    p.impl_->work = impl_->run([&](auto& pg) { return pg.allreduce(ts, c10d::AllreduceOptions()); });
  });
#else
  (void)tensor;
  (void)what;
#endif
  return p;
}

void PendingCollective::wait() {
  if (!impl_) return;
#if defined(CVTOCC_WITH_GLOO)
  timed_collective(impl_->rank, impl_->size, impl_->what, impl_->where, impl_->comm_seconds, [&] { impl_->work->wait(); });
#endif
  impl_.reset();
}

void Communicator::broadcast(std::vector<torch::Tensor>& tensors, int root, const std::string& what) {
  if (size_ == 1 || tensors.empty()) return;
#if defined(CVTOCC_WITH_GLOO)
  c10d::BroadcastOptions o;
  o.rootRank = root;
  timed_collective(rank_, size_, what, where_, &comm_seconds_, [&] {
    launch_each_then_wait(tensors, [&](std::vector<torch::Tensor>& one) {
      return impl_->run([&](auto& pg) { return pg.broadcast(one, o); });
    });
  });
#else
  (void)root;
  (void)what;
#endif
}

std::vector<double> Communicator::all_reduce_sum(const std::vector<double>& values, const std::string& what) {
  if (size_ == 1 || values.empty()) return values;
  auto t = torch::tensor(values, torch::kFloat64).to(device_);
  std::vector<torch::Tensor> one{t};
  all_reduce_sum(one, what);
  const auto host = one[0].to(torch::kCPU).contiguous();
  return std::vector<double>(host.data_ptr<double>(), host.data_ptr<double>() + host.numel());
}

void Communicator::barrier(const std::string& what) {
  if (size_ == 1) return;
  // An all-reduce of one number: a barrier that also fails when a rank is gone.
  (void)all_reduce_sum(std::vector<double>{1.0}, what);
}

}  // namespace cvtocc
