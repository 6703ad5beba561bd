// Data-parallel ranks on PyTorch's own c10d (issue 16): the torchrun environment, a c10d::TCPStore for the
// rendezvous, and a process group from the LibTorch cvtocc is built against: ProcessGroupGloo on the CPU,
// ProcessGroupNCCL for CUDA devices when the LibTorch has it. No transport of our own.
//
// A run is one process per rank. `cvtocc train --nproc N` starts N local ranks itself (local_launcher.h); any
// other launcher (torchrun, Slurm's srun with the variables set) works unchanged, because a rank only reads
//   RANK, WORLD_SIZE, LOCAL_RANK (default RANK), MASTER_ADDR (default 127.0.0.1), MASTER_PORT (default 29500).
// Rank 0 hosts the store. Every collective has the group's timeout: a rank that dies makes the others fail
// within it (usually at once: its sockets close), with an error naming the collective and the step.
#pragma once

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>

namespace cvtocc {

struct DistributedEnv {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
};

/// The torchrun variables of this process: nothing when WORLD_SIZE is unset; a usage Error naming the variable
/// when one is malformed or inconsistent (RANK outside [0, WORLD_SIZE), a port outside 1..65535, ...).
std::optional<DistributedEnv> distributed_env_from_environment();

/// Whether this build can form a group of more than one rank (c10d with Gloo: USE_C10D_GLOO and gloo's headers).
bool distributed_available();

/// A collective launched and not yet waited for (Communicator::all_reduce_sum_async).
class PendingCollective {
 public:
  PendingCollective();
  ~PendingCollective();
  PendingCollective(PendingCollective&&) noexcept;
  PendingCollective& operator=(PendingCollective&&) noexcept;
  /// Waits for it; a dead or timed-out rank is an input Error naming the collective.
  void wait();

 private:
  friend class Communicator;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One rank's view of the group. A world of one needs no store and no process group: every collective is the
/// identity, so single-process code runs the same calls.
class Communicator {
 public:
  /// The single-process world.
  Communicator();
  /// Joins the group `env` describes for tensors on `device` (Gloo on the CPU, NCCL on CUDA when built with it);
  /// waits up to `timeout` for the other ranks. Throws an input Error when the rendezvous fails.
  Communicator(const DistributedEnv& env, const c10::Device& device, std::chrono::milliseconds timeout);
  ~Communicator();
  Communicator(const Communicator&) = delete;
  Communicator& operator=(const Communicator&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool is_root() const { return rank_ == 0; }
  const std::string& backend() const { return backend_; }

  /// In-place sums over the ranks, all launched before any is waited for (so that they overlap). `what` names
  /// the collective in the error a dead or timed-out rank produces.
  void all_reduce_sum(std::vector<torch::Tensor>& tensors, const std::string& what);
  /// One in-place sum launched now; its result is there after wait(). The ranks must launch their collectives
  /// in the same order.
  PendingCollective all_reduce_sum_async(torch::Tensor& tensor, const std::string& what);
  /// In-place copies of rank `root`'s tensors.
  void broadcast(std::vector<torch::Tensor>& tensors, int root, const std::string& what);
  /// A sum of doubles over the ranks (on the host).
  std::vector<double> all_reduce_sum(const std::vector<double>& values, const std::string& what);
  void barrier(const std::string& what);

  /// Seconds spent inside collectives since construction (the share of a step spent communicating).
  double communication_seconds() const { return comm_seconds_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int rank_ = 0, size_ = 1;
  std::string backend_ = "none";
  std::string where_;  ///< the store's address, host:port (named in failures)
  c10::Device device_{c10::kCPU};
  double comm_seconds_ = 0.0;
};

}  // namespace cvtocc
