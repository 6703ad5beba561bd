// The data-parallel layer (distributed/): the torchrun environment, and two ranks of a real c10d Gloo group on
// loopback (two threads of this process, each with its own Communicator), bounded in time by the group timeout.
#include <cstdlib>
#include <functional>
#include <thread>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/distributed/data_parallel.h"
#include "cvtocc/distributed/local_launcher.h"
#include "cvtocc/distributed/process_group.h"

namespace cvtocc {
namespace {

using Vars = std::vector<std::pair<std::string, std::string>>;

class ScopedEnv {
 public:
  explicit ScopedEnv(const Vars& vars) {
    for (const char* n : {"RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"}) ::unsetenv(n);
    for (const auto& [k, v] : vars) ::setenv(k.c_str(), v.c_str(), 1);
  }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;
  ~ScopedEnv() {
    for (const char* n : {"RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"}) ::unsetenv(n);
  }
};

std::string usage_error_of(const std::vector<std::pair<std::string, std::string>>& vars) {
  ScopedEnv env(vars);
  try {
    distributed_env_from_environment();
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 2);
    return e.what();
  }
  return "";
}

TEST(DistributedEnv, TorchrunVariables) {
  {
    ScopedEnv env(Vars{});
    EXPECT_FALSE(distributed_env_from_environment().has_value());
  }
  {
    ScopedEnv env(Vars{{"RANK", "1"}, {"WORLD_SIZE", "4"}, {"MASTER_ADDR", "10.0.0.7"}, {"MASTER_PORT", "29511"}});
    const auto e = distributed_env_from_environment();
    ASSERT_TRUE(e.has_value());
    EXPECT_EQ(e->rank, 1);
    EXPECT_EQ(e->world_size, 4);
    EXPECT_EQ(e->local_rank, 1);  // LOCAL_RANK defaults to RANK
    EXPECT_EQ(e->master_addr, "10.0.0.7");
    EXPECT_EQ(e->master_port, 29511);
  }
  {
    ScopedEnv env(Vars{{"WORLD_SIZE", "1"}});
    const auto e = distributed_env_from_environment();
    ASSERT_TRUE(e.has_value());
    EXPECT_EQ(e->rank, 0);
    EXPECT_EQ(e->master_port, 29500);
  }
  EXPECT_NE(usage_error_of({{"WORLD_SIZE", "2"}}).find("RANK is not"), std::string::npos);
  EXPECT_NE(usage_error_of({{"WORLD_SIZE", "2"}, {"RANK", "2"}}).find("outside [0, WORLD_SIZE=2)"), std::string::npos);
  EXPECT_NE(usage_error_of({{"WORLD_SIZE", "two"}}).find("WORLD_SIZE='two' is not an integer"), std::string::npos);
  EXPECT_NE(usage_error_of({{"WORLD_SIZE", "2"}, {"RANK", "0"}, {"MASTER_PORT", "70000"}}).find("not a port"),
            std::string::npos);
}

TEST(Communicator, AWorldOfOneIsTheIdentity) {
  Communicator solo;
  EXPECT_EQ(solo.size(), 1);
  EXPECT_TRUE(solo.is_root());
  std::vector<torch::Tensor> t{torch::arange(4.0)};
  solo.all_reduce_sum(t, "test");
  EXPECT_TRUE(torch::equal(t[0], torch::arange(4.0)));
  EXPECT_EQ(solo.all_reduce_sum(std::vector<double>{2.5}, "test"), std::vector<double>{2.5});
  solo.barrier("test");
}

// Runs f(rank, communicator) on `world` threads that form one Gloo group on loopback.
void with_group(int world, const std::function<void(int, Communicator&)>& f) {
  if (!distributed_available()) GTEST_SKIP() << "built without c10d Gloo";
  const int port = free_local_port();
  std::vector<std::thread> threads;
  std::vector<std::string> errors(world);
  for (int r = 0; r < world; ++r) {
    threads.emplace_back([&, r] {
      try {
        DistributedEnv env;
        env.rank = r;
        env.world_size = world;
        env.master_port = port;
        Communicator comm(env, torch::kCPU, std::chrono::seconds(30));
        f(r, comm);
      } catch (const std::exception& e) {
        errors[r] = e.what();
      }
    });
  }
  for (auto& t : threads) t.join();
  for (int r = 0; r < world; ++r) EXPECT_EQ(errors[r], "") << "rank " << r;
}

TEST(Communicator, TwoRanksSumBroadcastAndAgree) {
  with_group(2, [](int rank, Communicator& comm) {
    EXPECT_EQ(comm.size(), 2);
    EXPECT_EQ(comm.backend(), "gloo");
    std::vector<torch::Tensor> t{torch::full({3}, rank + 1.0), torch::full({2, 2}, 10.0 * (rank + 1))};
    comm.all_reduce_sum(t, "test sum");
    EXPECT_TRUE(torch::equal(t[0], torch::full({3}, 3.0)));
    EXPECT_TRUE(torch::equal(t[1], torch::full({2, 2}, 30.0)));
    EXPECT_EQ(comm.all_reduce_sum(std::vector<double>{0.25 * (rank + 1), 1.0}, "test"), (std::vector<double>{0.75, 2.0}));
    const auto mine = torch::full({4}, static_cast<float>(rank + 7));
    broadcast_from_root(comm, {mine}, "test broadcast");
    EXPECT_TRUE(torch::equal(mine, torch::full({4}, 7.0f)));
    comm.barrier("test barrier");
    EXPECT_GT(comm.communication_seconds(), 0.0);
  });
}

// The bucketed all-reduce equals one all-reduce per parameter, on gradients that differ per rank, with a
// parameter that has a gradient on one rank only (zeros on the other) and one that has none anywhere.
TEST(GradientAllReduce, BucketsEqualThePerParameterReference) {
  // Deterministic values (the two ranks are threads of one process and share its random generator).
  const auto grad_of = [](int rank, size_t i, const torch::Tensor& p) {
    return torch::arange(p.numel(), torch::kFloat32).view(p.sizes()) * 0.01f * static_cast<float>(rank + 1) +
           static_cast<float>(i + 1);
  };
  with_group(2, [&](int rank, Communicator& comm) {
    std::vector<torch::Tensor> a, b;
    for (const auto& shape : std::vector<std::vector<int64_t>>{{5, 3}, {7}, {2, 2, 2}, {300}, {4}, {1}}) {
      int64_t n = 1;
      for (auto d : shape) n *= d;
      const auto p = torch::linspace(-1, 1, n).view(shape).requires_grad_();
      a.push_back(p);
      b.push_back(p.detach().clone().requires_grad_());
    }
    for (size_t i = 0; i < a.size(); ++i) {
      if (i == 4) continue;               // no gradient anywhere
      if (i == 2 && rank == 1) continue;  // a gradient on rank 0 only
      a[i].mutable_grad() = grad_of(rank, i, a[i]);
      b[i].mutable_grad() = grad_of(rank, i, b[i]);
    }
    GradientAllReduce buckets(a, /*bucket_bytes=*/256);  // several buckets, a parameter larger than one
    EXPECT_GT(buckets.buckets(), 2);
    buckets.reduce(comm, 2.0, "test gradients");
    reduce_gradients_reference(comm, b, 2.0, "test gradients (reference)");
    for (size_t i = 0; i < a.size(); ++i) {
      if (i == 4) {
        EXPECT_FALSE(a[i].grad().defined());
        EXPECT_FALSE(b[i].grad().defined());
        continue;
      }
      ASSERT_TRUE(a[i].grad().defined()) << i;
      const auto sum = i == 2 ? grad_of(0, i, a[i]) : grad_of(0, i, a[i]) + grad_of(1, i, a[i]);
      EXPECT_TRUE(torch::allclose(a[i].grad(), sum / 2.0, 1e-6, 1e-6)) << i;
      EXPECT_TRUE(torch::equal(a[i].grad(), b[i].grad())) << i;
    }
  });
}

// The overlapped path (buckets launched by hooks during the backward) gives the gradients of the plain path,
// bit for bit, also when the ranks finish different buckets during the backward: a parameter used on rank 0 only
// and one used nowhere.
TEST(GradientAllReduce, OverlapWithTheBackwardEqualsReducingAfterIt) {
  struct Net {
    torch::Tensor w1, b1, w2, branch, unused;
    // Buckets are cut from the end (the backward finishes the last layers first): [w2] [b1] [branch] [w1]
    // [unused]. The loss's graph does not reach `unused` (nor `branch` on rank 1): arm() counts them finished,
    // so every bucket goes out during the backward, on each rank in the same order.
    std::vector<torch::Tensor> params() const { return {unused, w1, branch, b1, w2}; }
  };
  const auto make = [] {
    Net n;
    n.w1 = torch::linspace(-1, 1, 24).view({6, 4}).requires_grad_();
    n.b1 = torch::linspace(0, 0.5, 6).requires_grad_();
    n.w2 = torch::linspace(1, -1, 18).view({3, 6}).requires_grad_();
    n.branch = torch::linspace(0.2, 0.4, 3).requires_grad_();
    n.unused = torch::ones({5}).requires_grad_();
    return n;
  };
  const auto loss_of = [](const Net& n, int rank) {
    const auto x = torch::linspace(-1, 1, 8).view({2, 4}) * static_cast<float>(rank + 1);
    auto y = torch::relu(torch::matmul(x, n.w1.t()) + n.b1);
    auto z = torch::matmul(y, n.w2.t());
    if (rank == 0) z = z * n.branch;  // rank 1 gives `branch` no gradient; nobody gives `unused` one
    return z.pow(2).sum();
  };
  with_group(2, [&](int rank, Communicator& comm) {
    Net a = make(), b = make();
    GradientAllReduce overlapped(a.params(), /*bucket_bytes=*/32);  // one or two parameters a bucket
    GradientAllReduce plain(b.params(), 32);
    overlapped.enable_overlap(comm, "test overlapped");
    EXPECT_TRUE(overlapped.overlapping());
    {
      const auto loss = loss_of(a, rank);
      overlapped.arm(loss);
      loss.backward();
    }
    overlapped.reduce(comm, 2.0, "test overlapped");
    EXPECT_EQ(overlapped.buckets(), 5);
    EXPECT_EQ(overlapped.overlapped_buckets(), 5);  // all launched before reduce()
    loss_of(b, rank).backward();
    plain.reduce(comm, 2.0, "test plain");
    const auto pa = a.params(), pb = b.params();
    for (size_t i = 0; i < pa.size(); ++i) {
      ASSERT_EQ(pa[i].grad().defined(), pb[i].grad().defined()) << i;
      if (pa[i].grad().defined()) EXPECT_TRUE(torch::equal(pa[i].grad(), pb[i].grad())) << i;
    }
    EXPECT_TRUE(pa[2].grad().defined());   // branch: rank 0's gradient, zeros from rank 1
    EXPECT_FALSE(pa[0].grad().defined());  // unused: none anywhere, none after
    // A second step through the same hooks.
    for (auto& p : pa) p.mutable_grad() = torch::Tensor();
    {
      const auto loss = loss_of(a, rank);
      overlapped.arm(loss);
      loss.backward();
    }
    overlapped.reduce(comm, 2.0, "test overlapped, step 2");
    for (size_t i = 0; i < pa.size(); ++i) {
      if (pa[i].grad().defined()) EXPECT_TRUE(torch::equal(pa[i].grad(), pb[i].grad())) << "step 2, " << i;
    }
    // A rank with no backward (its loss was not finite): reduce() launches all its buckets, zero-filled.
    for (auto& p : pa) p.mutable_grad() = torch::Tensor();
    for (auto& p : pb) p.mutable_grad() = torch::Tensor();
    if (rank == 0) {
      const auto loss = loss_of(a, rank);
      overlapped.arm(loss);
      loss.backward();
      loss_of(b, rank).backward();
    } else {
      overlapped.arm(torch::Tensor());
    }
    overlapped.reduce(comm, 2.0, "test overlapped, step 3");
    plain.reduce(comm, 2.0, "test plain, step 3");
    EXPECT_EQ(overlapped.overlapped_buckets(), 5);
    for (size_t i = 0; i < pa.size(); ++i) {
      ASSERT_EQ(pa[i].grad().defined(), pb[i].grad().defined()) << "step 3, " << i;
      if (pa[i].grad().defined()) EXPECT_TRUE(torch::equal(pa[i].grad(), pb[i].grad())) << "step 3, " << i;
    }
  });
}

TEST(Communicator, ADeadRankFailsTheOthersWithinTheTimeout) {
  if (!distributed_available()) GTEST_SKIP() << "built without c10d Gloo";
  const int port = free_local_port();
  std::string error;
  const auto t0 = std::chrono::steady_clock::now();
  std::thread survivor([&] {
    try {
      DistributedEnv env;
      env.rank = 0;
      env.world_size = 2;
      env.master_port = port;
      Communicator comm(env, torch::kCPU, std::chrono::seconds(5));
      std::vector<torch::Tensor> t{torch::ones({8})};
      comm.all_reduce_sum(t, "the test's all-reduce");
    } catch (const std::exception& e) {
      error = e.what();
    }
  });
  std::thread quitter([&] {
    DistributedEnv env;
    env.rank = 1;
    env.world_size = 2;
    env.master_port = port;
    try {
      Communicator comm(env, torch::kCPU, std::chrono::seconds(5));
      // Leaves without taking part: its sockets close when comm goes.
    } catch (const std::exception&) {
    }
  });
  quitter.join();
  survivor.join();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(error.find("rank 0 of 2: the test's all-reduce failed: another rank died or timed out (the group of "
                       "127.0.0.1:" + std::to_string(port)),
            std::string::npos)
      << error;
  EXPECT_EQ(error.find("c10d"), std::string::npos) << error;  // our line, not the library's text
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  EXPECT_LT(seconds, 20.0);
}

// The rendezvous failures in one line each, naming the rank, the address and what was waited for, without the
// library's exception text: rank 0 whose peer never joins, and a rank whose store (rank 0) is not there.
TEST(Communicator, ARendezvousThatFailsIsOneLineNamingTheRankAndTheAddress) {
  if (!distributed_available()) GTEST_SKIP() << "built without c10d Gloo";
  const int port = free_local_port();
  auto error_of = [&](int rank) {
    DistributedEnv env;
    env.rank = rank;
    env.world_size = 2;
    env.master_port = port;
    try {
      Communicator comm(env, torch::kCPU, std::chrono::seconds(1));
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string where = "127.0.0.1:" + std::to_string(port);
  const std::string lonely = error_of(0);
  EXPECT_NE(lonely.find("rank 0 of 2: waited 1 s at " + where + " for the other 1 rank to join"), std::string::npos)
      << lonely;
  const std::string unreachable = error_of(1);
  EXPECT_NE(unreachable.find("rank 1 of 2: cannot reach the rendezvous store at " + where + " within 1 s"),
            std::string::npos)
      << unreachable;
  for (const auto& e : {lonely, unreachable}) {
    EXPECT_EQ(e.find("c10d"), std::string::npos) << e;
    EXPECT_EQ(e.find("TCPStore"), std::string::npos) << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

}  // namespace
}  // namespace cvtocc
