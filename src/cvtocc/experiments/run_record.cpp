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

namespace {

double number_or_nan(const nlohmann::json& v) {
  return v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
}

nlohmann::json metrics_json(const std::map<std::string, double>& m) {
  nlohmann::json out = nlohmann::json::object();
  for (const auto& [k, v] : m) out[k] = std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v);
  return out;
}

void derive_metrics(RunRecord& rec) {
  rec.metrics = rec.measured;
  // A learning curve (runner.h): the metrics of the epoch checkpoints, and the final weights' at the run's steps.
  if (rec.checkpoints) {
    for (const auto& [steps, result] : rec.checkpoints->items()) {
      for (const auto& [k, v] : result.at("metrics").items()) rec.metrics["step:" + steps + ":" + k] = number_or_nan(v);
    }
    if (rec.train.log.contains("steps") && rec.train.log.at("steps").is_number_integer()) {
      const std::string final_steps = std::to_string(rec.train.log.at("steps").get<int64_t>());
      for (const auto& [k, v] : rec.measured) rec.metrics["step:" + final_steps + ":" + k] = v;
    }
  }
  // The history ablations (runner.h): each one's metrics, and the protocol's minus them, run by run.
  if (rec.history_ablations) {
    for (const auto& [ablation, result] : rec.history_ablations->items()) {
      if (!result.contains("metrics")) continue;  // an ablation the run could not take (its reason is kept)
      for (const auto& [k, v] : result.at("metrics").items()) {
        const double x = number_or_nan(v);
        rec.metrics["history:" + ablation + ":" + k] = x;
        const auto own = rec.measured.find(k);
        rec.metrics["reliance:" + ablation + ":" + k] =
            own == rec.measured.end() ? std::numeric_limits<double>::quiet_NaN() : own->second - x;
      }
    }
  }
}

}  // namespace

nlohmann::json run_record_json(const RunRecord& r) {
  nlohmann::json sessions = nlohmann::json::array();
  for (const auto& s : r.train.sessions) {
    sessions.push_back({{"started", s.started}, {"resumed", s.resumed}, {"wall_seconds", s.wall_seconds},
                        {"peak_rss_mib", s.peak_rss_mib}, {"result", s.result}});
    if (!s.commit.empty()) sessions.back()["commit"] = s.commit;
  }
  nlohmann::json eval = {{"wall_seconds", r.eval.wall_seconds}, {"peak_rss_mib", r.eval.peak_rss_mib},
                         {"frames", r.eval.frames},             {"streaming", r.eval.streaming},
                         {"speed_split", r.eval.speed_split}};
  if (r.eval.classes) eval["classes"] = *r.eval.classes;
  if (r.eval.confusion_matrix) eval["confusion_matrix"] = *r.eval.confusion_matrix;
  nlohmann::json j = {
      {"schema", kRunRecordSchema},
      {"grid", r.grid},
      {"grid_file", r.grid_file},
      {"tier", r.tier},
      {"cell", r.cell},
      {"label", r.label},
      {"seed", r.seed},
      {"fingerprint", r.fingerprint},
      {"config_file", r.config_file},
      {"overrides", r.overrides},
      {"attrs", r.attrs},
      {"config_yaml", r.config_yaml},
      {"world", {{"key", r.world.key}, {"preset", r.world.preset}, {"seed", r.world.seed}, {"path", r.world.path}}},
      {"cvtocc", {{"version", r.version}, {"commit", r.commit}}},
      {"machine", r.machine},
      {"threads", r.threads},
      {"finished", r.finished},
      {"train", {{"sessions", sessions}, {"wall_seconds", r.train.wall_seconds},
                 {"peak_rss_mib", r.train.peak_rss_mib}, {"log", r.train.log}}},
      {"eval", eval},
      {"headline_classes", r.headline_classes},
      {"metrics", metrics_json(r.measured)},
      {"run_dir", r.run_dir},
  };
  if (r.device) j["device"] = *r.device;
  if (r.history_ablations) j["history_ablations"] = *r.history_ablations;
  if (r.checkpoints) j["checkpoints"] = *r.checkpoints;
  return j;
}

RunRecord run_record_from_json(const nlohmann::json& j, const std::string& origin) {
  RunRecord r;
  try {
    if (!j.is_object() || j.value("schema", std::string()) != kRunRecordSchema) {
      throw input_error(origin, ": not a run record (schema is not ", kRunRecordSchema, ")");
    }
    r.grid = j.at("grid").get<std::string>();
    r.grid_file = j.value("grid_file", std::string());
    r.tier = j.at("tier").get<std::string>();
    r.cell = j.at("cell").get<std::string>();
    r.label = j.value("label", std::string());
    r.seed = j.at("seed").get<uint64_t>();
    r.fingerprint = j.at("fingerprint").get<std::string>();
    r.config_file = j.value("config_file", std::string());
    r.overrides = j.value("overrides", std::vector<std::string>());
    r.attrs = j.value("attrs", nlohmann::json::object());
    r.config_yaml = j.value("config_yaml", std::string());
    if (j.contains("world")) {
      const auto& w = j.at("world");
      r.world = {w.value("key", std::string()), w.value("preset", std::string()), w.value("path", std::string()),
                 w.value("seed", uint64_t{0})};
    }
    if (j.contains("cvtocc")) {
      r.version = j.at("cvtocc").value("version", std::string());
      r.commit = j.at("cvtocc").value("commit", std::string());
    }
    r.machine = j.value("machine", nlohmann::json::object());
    r.threads = j.value("threads", 0);
    if (j.contains("device")) r.device = j.at("device").get<std::string>();
    r.finished = j.value("finished", std::string());
    if (j.contains("train")) {
      const auto& t = j.at("train");
      for (const auto& s : t.value("sessions", nlohmann::json::array())) {
        r.train.sessions.push_back({s.value("started", std::string()), s.value("resumed", false),
                                    s.value("wall_seconds", 0.0), s.value("peak_rss_mib", 0.0),
                                    s.value("result", std::string()), s.value("commit", std::string())});
      }
      r.train.wall_seconds = t.value("wall_seconds", 0.0);
      r.train.peak_rss_mib = t.value("peak_rss_mib", 0.0);
      r.train.log = t.value("log", nlohmann::json::object());
    }
    if (j.contains("eval")) {
      const auto& e = j.at("eval");
      r.eval.wall_seconds = e.value("wall_seconds", 0.0);
      r.eval.peak_rss_mib = e.value("peak_rss_mib", 0.0);
      r.eval.frames = e.value("frames", int64_t{0});
      r.eval.streaming = e.value("streaming", nlohmann::json());
      r.eval.speed_split = e.value("speed_split", nlohmann::json());
      if (e.contains("classes")) r.eval.classes = e.at("classes");
      if (e.contains("confusion_matrix")) r.eval.confusion_matrix = e.at("confusion_matrix");
    }
    r.headline_classes = j.value("headline_classes", std::vector<std::string>());
    for (const auto& [k, v] : j.at("metrics").items()) r.measured[k] = number_or_nan(v);
    if (j.contains("history_ablations")) r.history_ablations = j.at("history_ablations");
    if (j.contains("checkpoints")) r.checkpoints = j.at("checkpoints");
    r.run_dir = j.value("run_dir", std::string());
    derive_metrics(r);
  } catch (const nlohmann::json::exception& e) {
    throw input_error(origin, ": not a run record (", e.what(), ")");
  }
  return r;
}

RunRecord read_run_record(const fs::path& file) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_text_file(file));
  } catch (const nlohmann::json::exception& e) {
    throw input_error(file.string(), ": not a run record (", e.what(), ")");
  }
  RunRecord rec = run_record_from_json(j, file.string());
  rec.file = file;
  return rec;
}

void write_run_record(RunRecord& rec) {
  derive_metrics(rec);
  write_text_atomically(rec.file, run_record_json(rec).dump(2) + "\n");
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
