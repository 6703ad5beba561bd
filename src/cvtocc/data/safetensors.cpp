#include "cvtocc/data/safetensors.h"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <set>

#include <nlohmann/json.hpp>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

struct StDtype {
  const char* name;
  torch::ScalarType type;
  int size;
};
const StDtype kStDtypes[] = {
    {"F64", torch::kFloat64, 8}, {"F32", torch::kFloat32, 4}, {"F16", torch::kFloat16, 2},
    {"BF16", torch::kBFloat16, 2}, {"I64", torch::kInt64, 8}, {"I32", torch::kInt32, 4},
    {"I16", torch::kInt16, 2},   {"I8", torch::kInt8, 1},     {"U8", torch::kUInt8, 1},
    {"BOOL", torch::kBool, 1},
};

constexpr uint64_t kMaxHeader = 100u << 20;

// The header's length from a file's first 8 bytes (little-endian), checked against the file's size.
uint64_t header_length(const unsigned char* first8, uint64_t file_size, const std::string& what) {
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | first8[i];
  if (n > kMaxHeader || n > file_size - 8) throw input_error(what, ": safetensors header length ", n, " is invalid (truncated file?)");
  return n;
}

// The header's JSON object.
nlohmann::json parse_header(const char* begin, uint64_t n, const std::string& what) {
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(begin, begin + n);
  } catch (const std::exception& e) {
    throw input_error(what, ": safetensors header is not valid JSON: ", e.what());
  }
  if (!header.is_object()) throw input_error(what, ": safetensors header is not a JSON object");
  return header;
}

// The "__metadata__" entry's strings.
std::map<std::string, std::string> header_metadata(const nlohmann::json& info, const std::string& what) {
  if (!info.is_object()) throw input_error(what, ": __metadata__ must be an object of strings");
  std::map<std::string, std::string> out;
  for (const auto& [k, v] : info.items()) {
    if (!v.is_string()) throw input_error(what, ": __metadata__.", k, " must be a string");
    out[k] = v.get<std::string>();
  }
  return out;
}

}  // namespace

SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& what) {
  if (bytes.size() < 8) throw input_error(what, ": not a safetensors file (", bytes.size(), " bytes)");
  const uint64_t n = header_length(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), what);
  const nlohmann::json header = parse_header(bytes.data() + 8, n, what);
  const uint64_t data_start = 8 + n;
  const uint64_t data_size = bytes.size() - data_start;
  SafetensorsFile out;
  std::vector<std::pair<uint64_t, std::string>> order;
  std::map<std::string, torch::Tensor> by_name;
  for (const auto& [name, info] : header.items()) {
    if (name == "__metadata__") {
      out.metadata = header_metadata(info, what);
      continue;
    }
    const std::string where = what + ": tensor '" + name + "'";
    if (!info.is_object() || !info.contains("dtype") || !info.contains("shape") || !info.contains("data_offsets") ||
        !info["dtype"].is_string() || !info["shape"].is_array() || !info["data_offsets"].is_array() ||
        info["data_offsets"].size() != 2) {
      throw input_error(where, ": expected {dtype, shape, data_offsets}");
    }
    const std::string dt = info["dtype"].get<std::string>();
    const StDtype* d = nullptr;
    for (const auto& c : kStDtypes) {
      if (dt == c.name) d = &c;
    }
    if (!d) throw input_error(where, ": unsupported dtype ", dt);
    std::vector<int64_t> shape;
    uint64_t count = 1;
    for (const auto& s : info["shape"]) {
      if (!s.is_number_unsigned()) throw input_error(where, ": shape entries must be non-negative integers");
      const uint64_t v = s.get<uint64_t>();
      if (v != 0 && count > (uint64_t{1} << 40) / v) throw input_error(where, ": shape too large");
      count *= v;
      shape.push_back(static_cast<int64_t>(v));
    }
    const auto& off = info["data_offsets"];
    if (!off[0].is_number_unsigned() || !off[1].is_number_unsigned()) throw input_error(where, ": bad data_offsets");
    const uint64_t begin = off[0].get<uint64_t>(), end = off[1].get<uint64_t>();
    if (begin > end || end > data_size) throw input_error(where, ": data_offsets [", begin, ", ", end, "] outside the data (", data_size, " bytes; truncated file?)");
    if (end - begin != count * d->size) {
      throw input_error(where, ": data_offsets span ", end - begin, " bytes, but ", dt, " ", shape_string(shape), " needs ", count * d->size);
    }
    auto t = torch::empty(shape, torch::TensorOptions().dtype(d->type));
    if (count) std::memcpy(t.data_ptr(), bytes.data() + data_start + begin, end - begin);
    if (d->type == torch::kBool) {
      auto* p = static_cast<unsigned char*>(t.data_ptr());
      for (uint64_t i = 0; i < count; ++i) p[i] = p[i] != 0;
    }
    order.emplace_back(begin, name);
    by_name.emplace(name, std::move(t));
  }
  std::sort(order.begin(), order.end());
  for (const auto& [begin, name] : order) out.tensors.emplace_back(name, by_name.at(name));
  return out;
}

SafetensorsFile load_safetensors(const std::filesystem::path& path) {
  return parse_safetensors(read_text_file(path), path.string());
}

std::map<std::string, std::string> load_safetensors_metadata(const std::filesystem::path& path) {
  const std::string what = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) throw input_error(what, ": cannot open for reading");
  in.seekg(0, std::ios::end);
  const auto size = static_cast<uint64_t>(in.tellg());
  in.seekg(0);
  unsigned char length[8] = {};
  if (size < 8 || !in.read(reinterpret_cast<char*>(length), 8)) {
    throw input_error(what, ": not a safetensors file (", size, " bytes)");
  }
  const uint64_t n = header_length(length, size, what);
  std::string bytes(n, '\0');
  if (!in.read(bytes.data(), static_cast<std::streamsize>(n))) throw input_error(what, ": cannot read the header");
  const nlohmann::json header = parse_header(bytes.data(), n, what);
  return header.contains("__metadata__") ? header_metadata(header.at("__metadata__"), what)
                                         : std::map<std::string, std::string>();
}

std::string serialize_safetensors(const NamedTensors& tensors, const std::map<std::string, std::string>& metadata) {
  nlohmann::json header = nlohmann::json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::set<std::string> seen;
  uint64_t offset = 0;
  std::vector<torch::Tensor> data;
  for (const auto& [name, tensor] : tensors) {
    if (name == "__metadata__" || !seen.insert(name).second) {
      throw input_error("safetensors: duplicate or reserved tensor name '", name, "'");
    }
    const StDtype* d = nullptr;
    for (const auto& c : kStDtypes) {
      if (tensor.scalar_type() == c.type) d = &c;
    }
    if (!d) throw input_error("safetensors: tensor '", name, "' has unsupported dtype ", c10::toString(tensor.scalar_type()));
    auto t = tensor.detach().to(torch::kCPU).contiguous();
    const uint64_t size = static_cast<uint64_t>(t.numel()) * d->size;
    header[name] = {{"dtype", d->name}, {"shape", t.sizes().vec()}, {"data_offsets", {offset, offset + size}}};
    offset += size;
    data.push_back(std::move(t));
  }
  std::string json = header.dump();
  json.append((8 - json.size() % 8) % 8, ' ');  // data 8-byte aligned
  std::string out;
  out.reserve(8 + json.size() + offset);
  uint64_t n = json.size();
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((n >> (8 * i)) & 0xff));
  out += json;
  for (const auto& t : data) {
    if (t.numel() > 0) out.append(static_cast<const char*>(t.data_ptr()), static_cast<size_t>(t.nbytes()));
  }
  return out;
}

void save_safetensors(const std::filesystem::path& path, const NamedTensors& tensors,
                      const std::map<std::string, std::string>& metadata) {
  write_text_atomically(path, serialize_safetensors(tensors, metadata));
}

NamedTensors load_model_weights(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) throw input_error(path.string(), ": no such weights or checkpoint file");
  const auto file = load_safetensors(path);
  NamedTensors out;
  for (const auto& [name, t] : file.tensors) {
    if (name.find('/') == std::string::npos) out.emplace_back(name, t);
  }
  if (out.empty()) throw input_error(path.string(), ": holds no model tensors");
  return out;
}

}  // namespace cvtocc
