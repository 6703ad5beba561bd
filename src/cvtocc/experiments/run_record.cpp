#include "cvtocc/experiments/run_record.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/runtime.h"

namespace cvtocc::experiments {

namespace fs = std::filesystem;

namespace {

double percent(const nlohmann::json& v) {
  return v.is_number() ? 100.0 * v.get<double>() : std::numeric_limits<double>::quiet_NaN();
}

double ratio_percent(double num, double den) {
  return den > 0 ? 100.0 * num / den : std::numeric_limits<double>::quiet_NaN();
}

// How much the prediction fills against the ground truth, from the report's confusion matrix (rows ground
// truth, columns prediction, over the evaluated voxels).
void add_prediction_volume(const nlohmann::json& r, const std::string& origin, std::map<std::string, double>& m) {
  const auto classes = r.at("classes").get<std::vector<std::string>>();
  const auto& cm = r.at("confusion_matrix");
  const size_t n = classes.size();
  const int64_t free = r.at("free_label").get<int64_t>();
  if (free < 0 || static_cast<size_t>(free) >= n) {
    throw input_error(origin, ": free_label ", free, " is not one of the ", n, " classes");
  }
  if (!cm.is_array() || cm.size() != n) throw input_error(origin, ": confusion_matrix is not ", n, " x ", n);
  std::vector<double> gt(n, 0.0), pred(n, 0.0);
  double free_as_occupied = 0, occupied_as_free = 0;
  for (size_t g = 0; g < n; ++g) {
    if (!cm[g].is_array() || cm[g].size() != n) throw input_error(origin, ": confusion_matrix is not ", n, " x ", n);
    for (size_t p = 0; p < n; ++p) {
      const double c = cm[g][p].get<double>();
      if (!(c >= 0)) throw input_error(origin, ": confusion_matrix[", g, "][", p, "] is not a count");
      gt[g] += c;
      pred[p] += c;
      if (g == static_cast<size_t>(free) && p != g) free_as_occupied += c;
      if (g != static_cast<size_t>(free) && p == static_cast<size_t>(free)) occupied_as_free += c;
    }
  }
  double gt_occupied = 0, pred_occupied = 0;
  for (size_t c = 0; c < n; ++c) {
    if (c == static_cast<size_t>(free)) continue;
    gt_occupied += gt[c];
    pred_occupied += pred[c];
    m["volume:" + classes[c]] = ratio_percent(pred[c], gt[c]);
  }
  m["occupied_volume"] = ratio_percent(pred_occupied, gt_occupied);
  m["free_as_occupied"] = ratio_percent(free_as_occupied, gt[free]);
  m["occupied_as_free"] = ratio_percent(occupied_as_free, gt_occupied);
}

}  // namespace

std::map<std::string, double> metrics_from_report(const nlohmann::json& r, const std::string& origin) {
  try {
    std::map<std::string, double> m;
    m["miou"] = percent(r.at("miou"));
    m["miou_nonfree"] = percent(r.at("miou_nonfree"));
    const auto& s = r.at("splits");
    m["occupied_iou"] = percent(s.at("binary").at("occupied_iou"));
    m["free_iou"] = percent(s.at("binary").at("free_iou"));
    m["near_miou"] = percent(s.at("range").at("near").at("miou"));
    m["far_miou"] = percent(s.at("range").at("far").at("miou"));
    m["fast_miou"] = percent(s.at("speed").at("fast").at("miou"));
    m["slow_miou"] = percent(s.at("speed").at("slow").at("miou"));
    for (const auto& [name, v] : r.at("per_class_iou").items()) m["class:" + name] = percent(v);
    if (r.contains("ray_iou") && r.at("ray_iou").is_object()) {  // reports made before RayIoU have none
      const auto& ray = r.at("ray_iou");
      m["rayiou"] = percent(ray.at("rayiou"));
      for (const auto& [key, v] : ray.at("at_threshold").items()) m[key] = percent(v);  // "rayiou@2", ...
    }
    if (r.contains("confusion_matrix")) add_prediction_volume(r, origin, m);
    return m;
  } catch (const nlohmann::json::exception& e) {
    throw input_error(origin, ": not an evaluation report (", e.what(), ")");
  }
}

RunRecord read_run_record(const fs::path& file) {
  RunRecord rec;
  rec.file = file;
  try {
    rec.json = nlohmann::json::parse(read_text_file(file));
    if (rec.json.value("schema", std::string()) != kRunRecordSchema) {
      throw input_error(file.string(), ": not a run record (schema is not ", kRunRecordSchema, ")");
    }
    rec.grid = rec.json.at("grid").get<std::string>();
    rec.tier = rec.json.at("tier").get<std::string>();
    rec.cell = rec.json.at("cell").get<std::string>();
    rec.seed = rec.json.at("seed").get<uint64_t>();
    rec.fingerprint = rec.json.at("fingerprint").get<std::string>();
    for (const auto& [k, v] : rec.json.at("metrics").items()) {
      rec.metrics[k] = v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
    }
    // A learning curve (runner.h): the metrics of the epoch checkpoints, and the final weights' at the run's steps.
    if (rec.json.contains("checkpoints")) {
      for (const auto& [steps, result] : rec.json.at("checkpoints").items()) {
        for (const auto& [k, v] : result.at("metrics").items()) {
          rec.metrics["step:" + steps + ":" + k] = v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
        }
      }
      const auto& log = rec.json.at("train").at("log");
      if (log.contains("steps") && log.at("steps").is_number_integer()) {
        const std::string final_steps = std::to_string(log.at("steps").get<int64_t>());
        for (const auto& [k, v] : rec.json.at("metrics").items()) {
          rec.metrics["step:" + final_steps + ":" + k] =
              v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
        }
      }
    }
    // The history ablations (runner.h): each one's metrics, and the protocol's minus them, run by run.
    if (rec.json.contains("history_ablations")) {
      for (const auto& [ablation, result] : rec.json.at("history_ablations").items()) {
        if (!result.contains("metrics")) continue;  // an ablation the run could not take (its reason is kept)
        for (const auto& [k, v] : result.at("metrics").items()) {
          const double x = v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
          rec.metrics["history:" + ablation + ":" + k] = x;
          const auto own = rec.metrics.find(k);
          rec.metrics["reliance:" + ablation + ":" + k] =
              own == rec.metrics.end() ? std::numeric_limits<double>::quiet_NaN() : own->second - x;
        }
      }
    }
  } catch (const nlohmann::json::exception& e) {
    throw input_error(file.string(), ": not a run record (", e.what(), ")");
  }
  return rec;
}

std::vector<RunRecord> read_run_records(const fs::path& dir) {
  std::vector<RunRecord> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file() && e.path().extension() == ".json") out.push_back(read_run_record(e.path()));
  }
  std::sort(out.begin(), out.end(), [](const RunRecord& a, const RunRecord& b) {
    return std::tie(a.tier, a.cell, a.seed) < std::tie(b.tier, b.cell, b.seed);
  });
  return out;
}

nlohmann::json machine_description() {
  char host[256] = {0};
  ::gethostname(host, sizeof(host) - 1);
  std::string cpu, mem;
  std::ifstream cpuinfo("/proc/cpuinfo");
  for (std::string line; std::getline(cpuinfo, line);) {
    if (line.rfind("model name", 0) == 0) {
      cpu = line.substr(line.find(':') + 2);
      break;
    }
  }
  std::ifstream meminfo("/proc/meminfo");
  for (std::string line; std::getline(meminfo, line);) {
    if (line.rfind("MemTotal:", 0) == 0) {
      std::istringstream in(line.substr(9));
      double kib = 0;
      in >> kib;
      char buf[32];
      std::snprintf(buf, sizeof(buf), "%.1f GiB", kib / (1 << 20));
      mem = buf;
      break;
    }
  }
  return {{"host", host}, {"cores", hardware_threads()}, {"cpu", cpu}, {"memory", mem}};
}

}  // namespace cvtocc::experiments
