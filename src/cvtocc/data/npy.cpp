#include "cvtocc/data/npy.h"

#include <algorithm>
#include <cctype>
#include <cstring>
#include <sstream>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

struct DtypeInfo {
  char kind;  // b, u, i, f
  int size;
  torch::ScalarType type;
};

constexpr DtypeInfo kDtypes[] = {
    {'b', 1, torch::kBool},  {'u', 1, torch::kUInt8},   {'i', 4, torch::kInt32},
    {'i', 8, torch::kInt64}, {'f', 4, torch::kFloat32}, {'f', 8, torch::kFloat64},
};

constexpr int64_t kMaxElements = int64_t{1} << 40;

/// Strict parser of the header dict: {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }
class HeaderParser {
 public:
  HeaderParser(const std::string& text, const std::string& what) : s_(text), what_(what) {}

  void parse(std::string& descr, bool& fortran, std::vector<int64_t>& shape) {
    bool have_descr = false, have_order = false, have_shape = false;
    ws();
    expect('{');
    while (true) {
      ws();
      if (peek() == '}') break;
      const std::string key = quoted();
      ws();
      expect(':');
      ws();
      if (key == "descr") {
        descr = quoted();
        have_descr = true;
      } else if (key == "fortran_order") {
        fortran = boolean();
        have_order = true;
      } else if (key == "shape") {
        shape = tuple();
        have_shape = true;
      } else {
        fail("unexpected header key '" + key + "'");
      }
      ws();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      ws();
      if (peek() != '}') fail("expected ',' or '}' in header");
    }
    if (!have_descr || !have_order || !have_shape) fail("header lacks descr, fortran_order or shape");
  }

 private:
  [[noreturn]] void fail(const std::string& msg) const { throw input_error(what_, ": bad .npy header: ", msg); }
  char peek() const { return pos_ < s_.size() ? s_[pos_] : '\0'; }
  void ws() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n' || s_[pos_] == '\r')) ++pos_;
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string quoted() {
    const char q = peek();
    if (q != '\'' && q != '"') fail("expected a quoted string");
    ++pos_;
    const auto end = s_.find(q, pos_);
    if (end == std::string::npos) fail("unterminated string");
    std::string out = s_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return out;
  }
  bool boolean() {
    if (s_.compare(pos_, 4, "True") == 0) return pos_ += 4, true;
    if (s_.compare(pos_, 5, "False") == 0) return pos_ += 5, false;
    fail("expected True or False");
  }
  std::vector<int64_t> tuple() {
    expect('(');
    std::vector<int64_t> out;
    while (true) {
      ws();
      if (peek() == ')') break;
      if (!std::isdigit(static_cast<unsigned char>(peek()))) fail("expected a non-negative integer in shape");
      int64_t v = 0;
      while (std::isdigit(static_cast<unsigned char>(peek()))) {
        v = v * 10 + (s_[pos_++] - '0');
        if (v > kMaxElements) fail("shape entry too large");
      }
      if (peek() == 'L') ++pos_;  // Python 2 longs
      out.push_back(v);
      ws();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      ws();
      if (peek() != ')') fail("expected ',' or ')' in shape");
    }
    ++pos_;
    if (out.size() > 32) fail("more than 32 dimensions");
    return out;
  }

  const std::string& s_;
  const std::string& what_;
  size_t pos_ = 0;
};

const DtypeInfo& dtype_of_descr(const std::string& descr, bool& swap, const std::string& what) {
  if (descr.size() < 3) throw input_error(what, ": unsupported dtype '", descr, "'");
  const char order = descr[0];
  const char kind = descr[1];
  int size = 0;
  try {
    size = std::stoi(descr.substr(2));
  } catch (...) {
    throw input_error(what, ": unsupported dtype '", descr, "'");
  }
  if (order != '<' && order != '>' && order != '|' && order != '=') {
    throw input_error(what, ": unsupported dtype '", descr, "'");
  }
  swap = order == '>' && size > 1;
  for (const auto& d : kDtypes) {
    if (d.kind == kind && d.size == size && descr.size() == 2 + std::to_string(size).size()) return d;
  }
  throw input_error(what, ": unsupported dtype '", descr,
                    "' (expected bool, uint8, int32, int64, float32 or float64)");
}

const DtypeInfo& dtype_of_tensor(torch::ScalarType t) {
  for (const auto& d : kDtypes) {
    if (d.type == t) return d;
  }
  throw input_error("cannot write dtype ", c10::toString(t), " to .npy");
}

std::string descr_of(const DtypeInfo& d) {
  return std::string(d.size == 1 ? "|" : "<") + d.kind + std::to_string(d.size);
}

}  // namespace

std::string shape_string(at::IntArrayRef shape) {
  std::ostringstream out;
  out << "(";
  for (size_t i = 0; i < shape.size(); ++i) out << (i ? ", " : "") << shape[i];
  if (shape.size() == 1) out << ",";
  out << ")";
  return out.str();
}

torch::Tensor parse_npy(const std::string& bytes, const std::string& what) {
  static const char kMagic[] = "\x93NUMPY";
  if (bytes.size() < 10 || std::memcmp(bytes.data(), kMagic, 6) != 0) {
    throw input_error(what, ": not a .npy array (bad magic)");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(bytes.data());
  const int major = u[6];
  uint64_t header_len = 0, offset = 0;
  if (major == 1) {
    header_len = u[8] | (u[9] << 8);
    offset = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) throw input_error(what, ": truncated .npy header");
    header_len = static_cast<uint64_t>(u[8]) | (static_cast<uint64_t>(u[9]) << 8) |
                 (static_cast<uint64_t>(u[10]) << 16) | (static_cast<uint64_t>(u[11]) << 24);
    offset = 12;
  } else {
    throw input_error(what, ": unsupported .npy format version ", major);
  }
  if (header_len > bytes.size() - offset) throw input_error(what, ": truncated .npy header");
  const std::string header = bytes.substr(offset, header_len);
  std::string descr;
  bool fortran = false;
  std::vector<int64_t> shape;
  HeaderParser(header, what).parse(descr, fortran, shape);
  bool swap = false;
  const DtypeInfo& d = dtype_of_descr(descr, swap, what);
  int64_t count = 1;
  for (const int64_t s : shape) {
    if (s != 0 && count > kMaxElements / s) throw input_error(what, ": shape ", shape_string(shape), " too large");
    count *= s;
  }
  const uint64_t data_offset = offset + header_len;
  const uint64_t expected = static_cast<uint64_t>(count) * static_cast<uint64_t>(d.size);
  const uint64_t available = bytes.size() - data_offset;
  if (available != expected) {
    throw input_error(what, ": expected ", expected, " bytes of data for shape ", shape_string(shape), " ", descr,
                      ", got ", available, available < expected ? " (truncated)" : "");
  }
  // Fortran order: the bytes are the C-order layout of the reversed shape.
  std::vector<int64_t> storage_shape = shape;
  if (fortran) std::reverse(storage_shape.begin(), storage_shape.end());
  auto t = torch::empty(storage_shape, torch::TensorOptions().dtype(d.type));
  auto* dst = static_cast<unsigned char*>(t.data_ptr());
  if (expected > 0) std::memcpy(dst, bytes.data() + data_offset, expected);  // an empty tensor has no storage
  if (swap) {
    for (uint64_t n = 0; n < expected; n += d.size) std::reverse(dst + n, dst + n + d.size);
  }
  if (d.type == torch::kBool) {
    // Any non-zero byte is True, as numpy's astype(bool); torch needs 0/1.
    for (uint64_t n = 0; n < expected; ++n) dst[n] = dst[n] != 0;
  }
  if (fortran && shape.size() > 1) {
    std::vector<int64_t> perm(shape.size());
    for (size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<int64_t>(perm.size() - 1 - i);
    t = t.permute(perm).contiguous();
  }
  return t;
}

std::string serialize_npy(const torch::Tensor& tensor) {
  TORCH_CHECK(tensor.device().is_cpu(), "serialize_npy: expected a CPU tensor");
  const DtypeInfo& d = dtype_of_tensor(tensor.scalar_type());
  const auto t = tensor.contiguous();
  std::string header = "{'descr': '" + descr_of(d) + "', 'fortran_order': False, 'shape': " +
                       shape_string(t.sizes()) + ", }";
  // Pad so that the data starts on a 64-byte boundary; the header ends with '\n'.
  const bool v2 = header.size() + 11 > 65535;
  const size_t prefix = v2 ? 12 : 10;
  const size_t total = ((prefix + header.size() + 1 + 63) / 64) * 64;
  header.append(total - prefix - header.size() - 1, ' ');
  header.push_back('\n');
  std::string out("\x93NUMPY", 6);
  out.push_back(static_cast<char>(v2 ? 2 : 1));
  out.push_back(0);
  const size_t hl = header.size();
  out.push_back(static_cast<char>(hl & 0xff));
  out.push_back(static_cast<char>((hl >> 8) & 0xff));
  if (v2) {
    out.push_back(static_cast<char>((hl >> 16) & 0xff));
    out.push_back(static_cast<char>((hl >> 24) & 0xff));
  }
  out += header;
  out.append(static_cast<const char*>(t.data_ptr()), static_cast<size_t>(t.numel()) * d.size);
  return out;
}

torch::Tensor load_npy(const std::filesystem::path& path) { return parse_npy(read_text_file(path), path.string()); }

void save_npy(const std::filesystem::path& path, const torch::Tensor& tensor) {
  write_text_atomically(path, serialize_npy(tensor));
}

NpzReader NpzReader::open(const std::filesystem::path& path) { return NpzReader(ZipReader::open(path)); }

NpzReader NpzReader::from_bytes(std::string bytes, std::string name) {
  return NpzReader(ZipReader::from_bytes(std::move(bytes), std::move(name)));
}

std::vector<std::string> NpzReader::keys() const {
  std::vector<std::string> out;
  for (auto name : zip_.member_names()) {
    if (name.size() > 4 && name.compare(name.size() - 4, 4, ".npy") == 0) name.resize(name.size() - 4);
    out.push_back(name);
  }
  return out;
}

bool NpzReader::contains(const std::string& key) const { return zip_.contains(key + ".npy"); }

torch::Tensor NpzReader::get(const std::string& key) const {
  if (!contains(key)) {
    std::string have;
    for (const auto& k : keys()) have += (have.empty() ? "" : ", ") + k;
    throw input_error(zip_.name(), ": no array '", key, "' (has: ", have.empty() ? "nothing" : have, ")");
  }
  return parse_npy(zip_.read(key + ".npy"), zip_.name() + ": member " + key);
}

torch::Tensor NpzReader::get(const std::string& key, const std::vector<int64_t>& shape,
                             const std::vector<torch::ScalarType>& dtypes) const {
  auto t = get(key);
  if (!shape.empty() && t.sizes() != at::IntArrayRef(shape)) {
    throw input_error(zip_.name(), ": member ", key, ": expected shape ", shape_string(shape), ", got ",
                      shape_string(t.sizes()));
  }
  if (!dtypes.empty() && std::find(dtypes.begin(), dtypes.end(), t.scalar_type()) == dtypes.end()) {
    std::string want;
    for (const auto d : dtypes) want += (want.empty() ? "" : " or ") + std::string(c10::toString(d));
    throw input_error(zip_.name(), ": member ", key, ": expected dtype ", want, ", got ",
                      c10::toString(t.scalar_type()));
  }
  return t;
}

std::string serialize_npz(const NamedTensors& arrays, bool compress) {
  std::vector<ZipMember> members;
  members.reserve(arrays.size());
  for (const auto& [name, t] : arrays) members.push_back({name + ".npy", serialize_npy(t)});
  return make_zip(members, compress);
}

void save_npz(const std::filesystem::path& path, const NamedTensors& arrays, bool compress) {
  write_text_atomically(path, serialize_npz(arrays, compress));
}

}  // namespace cvtocc
