#include "cvtocc/core/op_profile.h"

#include <algorithm>
#include <map>
#include <unordered_map>

#include <torch/csrc/autograd/profiler_legacy.h>

#include "cvtocc/core/error.h"

namespace cvtocc {

namespace prof = torch::autograd::profiler;

OpProfiler::~OpProfiler() {
  if (running_) {
    try {
      prof::disableProfilerLegacy();
    } catch (...) {
    }
  }
}

void OpProfiler::start(bool by_shape) {
  CVTOCC_INTERNAL_CHECK(!running_, "OpProfiler started twice");
  by_shape_ = by_shape;
  prof::enableProfilerLegacy(
      torch::profiler::impl::ProfilerConfig(torch::profiler::impl::ProfilerState::CPU, by_shape));
  running_ = true;
}

std::vector<OpTime> OpProfiler::stop() {
  CVTOCC_INTERNAL_CHECK(running_, "OpProfiler stopped before it started");
  running_ = false;
  const prof::thread_event_lists lists = prof::disableProfilerLegacy();
  std::map<std::string, OpTime> by_name;
  for (const auto& events : lists) {
    // Push and pop ranges nest on one thread; a pop closes the push with its handle.
    struct Open {
      const prof::LegacyEvent* push;
      double child_us;
    };
    std::vector<Open> stack;
    std::unordered_map<uint64_t, size_t> depth_of;
    for (const auto& e : events) {
      if (e.kind() == prof::EventKind::PushRange) {
        depth_of[e.handle()] = stack.size();
        stack.push_back({&e, 0.0});
      } else if (e.kind() == prof::EventKind::PopRange) {
        const auto it = depth_of.find(e.handle());
        if (it == depth_of.end() || it->second >= stack.size()) continue;  // opened before start()
        const size_t depth = it->second;
        depth_of.erase(it);
        // A range dropped earlier (below) can leave its depth to a later one: only its own push closes.
        if (stack[depth].push->handle() != e.handle()) continue;
        // Ranges left open above this one (not properly nested) are dropped.
        while (stack.size() > depth + 1) stack.pop_back();
        const Open open = stack.back();
        stack.pop_back();
        const double us = open.push->cpuElapsedUs(e);
        std::string name = open.push->name();
        if (by_shape_) {
          for (const auto& shape : open.push->shapes()) {
            if (shape.empty()) continue;
            name += " [";
            for (size_t d = 0; d < shape.size(); ++d) name += (d ? ", " : "") + std::to_string(shape[d]);
            name += "]";
          }
        }
        auto& t = by_name[name];
        t.name = name;
        t.calls += 1;
        t.total_seconds += us * 1e-6;
        t.self_seconds += (us - open.child_us) * 1e-6;
        if (!stack.empty()) stack.back().child_us += us;
      }
    }
  }
  std::vector<OpTime> out;
  for (auto& [name, t] : by_name) out.push_back(std::move(t));
  std::sort(out.begin(), out.end(), [](const OpTime& a, const OpTime& b) { return a.self_seconds > b.self_seconds; });
  return out;
}

}  // namespace cvtocc
