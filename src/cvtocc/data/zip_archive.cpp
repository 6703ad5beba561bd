#include "cvtocc/data/zip_archive.h"

#include <zlib.h>

#include <algorithm>
#include <cstring>
#include <limits>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

constexpr uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEndSig = 0x06054b50;
constexpr uint32_t kZip64EndSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;
/// Members larger than this are refused (a label volume is a few MiB).
constexpr uint64_t kMaxMemberBytes = uint64_t{16} << 30;

class Cursor {
 public:
  Cursor(const std::string& bytes, uint64_t pos, const std::string& what) : b_(bytes), pos_(pos), what_(what) {}
  void need(uint64_t n) const {
    if (pos_ > b_.size() || n > b_.size() - pos_) throw input_error(what_, ": truncated ZIP archive");
  }
  uint16_t u16() {
    need(2);
    const auto* p = reinterpret_cast<const unsigned char*>(b_.data() + pos_);
    pos_ += 2;
    return static_cast<uint16_t>(p[0] | (p[1] << 8));
  }
  uint32_t u32() {
    need(4);
    const auto* p = reinterpret_cast<const unsigned char*>(b_.data() + pos_);
    pos_ += 4;
    return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) | (static_cast<uint32_t>(p[2]) << 16) |
           (static_cast<uint32_t>(p[3]) << 24);
  }
  uint64_t u64() {
    const uint64_t lo = u32();
    const uint64_t hi = u32();
    return lo | (hi << 32);
  }
  std::string str(uint64_t n) {
    need(n);
    std::string s = b_.substr(pos_, n);
    pos_ += n;
    return s;
  }
  void skip(uint64_t n) {
    need(n);
    pos_ += n;
  }
  uint64_t pos() const { return pos_; }

 private:
  const std::string& b_;
  uint64_t pos_;
  const std::string& what_;
};

void put16(std::string& s, uint32_t v) {
  s.push_back(static_cast<char>(v & 0xff));
  s.push_back(static_cast<char>((v >> 8) & 0xff));
}
void put32(std::string& s, uint32_t v) {
  put16(s, v & 0xffff);
  put16(s, v >> 16);
}

std::string deflate_raw(const std::string& data) {
  z_stream zs{};
  if (deflateInit2(&zs, 6, Z_DEFLATED, -MAX_WBITS, 8, Z_DEFAULT_STRATEGY) != Z_OK) {
    throw internal_error("zlib deflateInit2 failed");
  }
  std::string out(deflateBound(&zs, static_cast<uLong>(data.size())), '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  zs.avail_in = static_cast<uInt>(data.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  const int rc = deflate(&zs, Z_FINISH);
  deflateEnd(&zs);
  if (rc != Z_STREAM_END) throw internal_error("zlib deflate failed");
  out.resize(zs.total_out);
  return out;
}

}  // namespace

ZipReader ZipReader::open(const std::filesystem::path& path) {
  return from_bytes(read_text_file(path), path.string());
}

ZipReader ZipReader::from_bytes(std::string bytes, std::string name) {
  ZipReader z;
  z.name_ = std::move(name);
  z.bytes_ = std::move(bytes);
  const std::string& b = z.bytes_;
  const std::string& what = z.name_;
  if (b.size() < 22) throw input_error(what, ": not a ZIP archive (", b.size(), " bytes)");
  // The end-of-central-directory record is in the last 64 KiB + 22 bytes.
  int64_t eocd = -1;
  const int64_t lowest = std::max<int64_t>(0, static_cast<int64_t>(b.size()) - 22 - 65535);
  for (int64_t p = static_cast<int64_t>(b.size()) - 22; p >= lowest; --p) {
    if (Cursor(b, p, what).u32() == kEndSig) {
      eocd = p;
      break;
    }
  }
  if (eocd < 0) throw input_error(what, ": not a ZIP archive (no end of central directory)");
  Cursor end(b, static_cast<uint64_t>(eocd) + 4, what);
  end.skip(4);  // disk numbers
  uint64_t count = end.u16();
  end.skip(2);
  uint64_t dir_size = end.u32();
  uint64_t dir_offset = end.u32();
  if (count == 0xffff || dir_offset == 0xffffffffu || dir_size == 0xffffffffu) {
    // zip64: the locator sits right before the end record.
    if (eocd < 20) throw input_error(what, ": damaged zip64 archive");
    Cursor loc(b, static_cast<uint64_t>(eocd) - 20, what);
    if (loc.u32() != kZip64LocatorSig) throw input_error(what, ": damaged zip64 archive (no locator)");
    loc.skip(4);
    Cursor end64(b, loc.u64(), what);
    if (end64.u32() != kZip64EndSig) throw input_error(what, ": damaged zip64 archive (no end record)");
    end64.skip(8 + 2 + 2 + 4 + 4 + 8);
    count = end64.u64();
    dir_size = end64.u64();
    dir_offset = end64.u64();
  }
  if (dir_offset > b.size() || dir_size > b.size() - dir_offset) {
    throw input_error(what, ": central directory lies outside the file (truncated?)");
  }
  if (count > dir_size / 46) throw input_error(what, ": central directory holds fewer entries than it claims");
  Cursor c(b, dir_offset, what);
  for (uint64_t n = 0; n < count; ++n) {
    if (c.u32() != kCentralSig) throw input_error(what, ": damaged central directory entry ", n);
    c.skip(4);  // versions
    const uint16_t flags = c.u16();
    Entry e;
    e.method = c.u16();
    c.skip(4);  // time, date
    e.crc = c.u32();
    e.compressed_size = c.u32();
    e.uncompressed_size = c.u32();
    const uint16_t name_len = c.u16(), extra_len = c.u16(), comment_len = c.u16();
    c.skip(8);  // disk, attributes
    e.local_header_offset = c.u32();
    e.name = c.str(name_len);
    const uint64_t extra_end = c.pos() + extra_len;
    c.need(extra_len);
    while (c.pos() + 4 <= extra_end) {
      const uint16_t id = c.u16(), len = c.u16();
      if (c.pos() + len > extra_end) throw input_error(what, ": member ", e.name, ": damaged extra field");
      Cursor x(b, c.pos(), what);
      if (id == 0x0001) {  // zip64: only the fields that overflowed are present, in this order
        uint64_t left = len;
        auto take = [&](uint64_t& field) {
          if (left < 8) throw input_error(what, ": member ", e.name, ": damaged zip64 field");
          field = x.u64();
          left -= 8;
        };
        if (e.uncompressed_size == 0xffffffffu) take(e.uncompressed_size);
        if (e.compressed_size == 0xffffffffu) take(e.compressed_size);
        if (e.local_header_offset == 0xffffffffu) take(e.local_header_offset);
      }
      c.skip(len);
    }
    c.skip(extra_end - c.pos());
    c.skip(comment_len);
    if (flags & 0x1) throw input_error(what, ": member ", e.name, " is encrypted");
    z.entries_.push_back(std::move(e));
  }
  return z;
}

std::vector<std::string> ZipReader::member_names() const {
  std::vector<std::string> names;
  for (const auto& e : entries_) names.push_back(e.name);
  return names;
}

bool ZipReader::contains(const std::string& member) const {
  return std::any_of(entries_.begin(), entries_.end(), [&](const Entry& e) { return e.name == member; });
}

const ZipReader::Entry& ZipReader::entry(const std::string& member) const {
  for (const auto& e : entries_) {
    if (e.name == member) return e;
  }
  throw input_error(name_, ": no member '", member, "'");
}

std::string ZipReader::read(const std::string& member) const {
  const Entry& e = entry(member);
  const std::string what = name_ + ": member " + member;
  Cursor local(bytes_, e.local_header_offset, what);
  if (local.u32() != kLocalSig) throw input_error(what, ": damaged local header");
  local.skip(22);
  const uint16_t name_len = local.u16(), extra_len = local.u16();
  local.skip(static_cast<uint64_t>(name_len) + extra_len);
  const uint64_t start = local.pos();
  local.need(e.compressed_size);
  // Deflate expands at most ~1032:1; a larger claim is damage, and must not drive an allocation.
  if (e.uncompressed_size > kMaxMemberBytes ||
      (e.method == 8 && e.uncompressed_size > e.compressed_size * 1032 + 1024)) {
    throw input_error(what, ": implausible uncompressed size ", e.uncompressed_size, " for ", e.compressed_size,
                      " compressed bytes (corrupt file)");
  }
  std::string out;
  if (e.method == 0) {
    if (e.compressed_size != e.uncompressed_size) throw input_error(what, ": stored member with mismatched sizes");
    out = bytes_.substr(start, e.compressed_size);
  } else if (e.method == 8) {
    out.resize(e.uncompressed_size);
    z_stream zs{};
    if (inflateInit2(&zs, -MAX_WBITS) != Z_OK) throw internal_error("zlib inflateInit2 failed");
    uint64_t in_left = e.compressed_size, out_done = 0;
    const char* in = bytes_.data() + start;
    int rc = Z_OK;
    // zlib counts in 32-bit chunks: feed large members piecewise.
    while (rc == Z_OK) {
      const uInt in_chunk = static_cast<uInt>(std::min<uint64_t>(in_left, 1u << 30));
      const uInt out_chunk = static_cast<uInt>(std::min<uint64_t>(out.size() - out_done, 1u << 30));
      zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in));
      zs.avail_in = in_chunk;
      zs.next_out = reinterpret_cast<Bytef*>(out.data() + out_done);
      zs.avail_out = out_chunk;
      rc = inflate(&zs, Z_NO_FLUSH);
      const uInt used_in = in_chunk - zs.avail_in, made = out_chunk - zs.avail_out;
      in += used_in;
      in_left -= used_in;
      out_done += made;
      if (rc == Z_OK && used_in == 0 && made == 0) rc = Z_BUF_ERROR;  // no progress
    }
    inflateEnd(&zs);
    if (rc != Z_STREAM_END || out_done != e.uncompressed_size) {
      throw input_error(what, ": corrupt compressed data");
    }
  } else {
    throw input_error(what, ": unsupported compression method ", e.method, " (expected stored or deflate)");
  }
  uLong running = crc32(0L, Z_NULL, 0);
  for (uint64_t off = 0; off < out.size();) {
    const uInt chunk = static_cast<uInt>(std::min<uint64_t>(out.size() - off, 1u << 30));
    running = crc32(running, reinterpret_cast<const Bytef*>(out.data() + off), chunk);
    off += chunk;
  }
  if (static_cast<uint32_t>(running) != e.crc) throw input_error(what, ": CRC mismatch (corrupt file)");
  return out;
}

std::string make_zip(const std::vector<ZipMember>& members, bool compress) {
  std::string out, central;
  for (const auto& m : members) {
    if (m.data.size() >= 0xffffffffu || out.size() >= 0xffffffffu) {
      throw input_error("ZIP member ", m.name, ": larger than 4 GiB is not supported by this writer");
    }
    uLong crc = crc32(0L, Z_NULL, 0);
    crc = crc32(crc, reinterpret_cast<const Bytef*>(m.data.data()), static_cast<uInt>(m.data.size()));
    const std::string packed = compress ? deflate_raw(m.data) : m.data;
    const uint32_t offset = static_cast<uint32_t>(out.size());
    const uint16_t method = compress ? 8 : 0;
    // local header
    put32(out, kLocalSig);
    put16(out, 20);
    put16(out, 0);
    put16(out, method);
    put16(out, 0);
    put16(out, 0x21);  // 1980-01-01: fixed, so identical content gives identical bytes
    put32(out, static_cast<uint32_t>(crc));
    put32(out, static_cast<uint32_t>(packed.size()));
    put32(out, static_cast<uint32_t>(m.data.size()));
    put16(out, static_cast<uint32_t>(m.name.size()));
    put16(out, 0);
    out += m.name;
    out += packed;
    // central directory entry
    put32(central, kCentralSig);
    put16(central, 20);
    put16(central, 20);
    put16(central, 0);
    put16(central, method);
    put16(central, 0);
    put16(central, 0x21);
    put32(central, static_cast<uint32_t>(crc));
    put32(central, static_cast<uint32_t>(packed.size()));
    put32(central, static_cast<uint32_t>(m.data.size()));
    put16(central, static_cast<uint32_t>(m.name.size()));
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put32(central, 0);
    put32(central, offset);
    central += m.name;
  }
  const uint32_t dir_offset = static_cast<uint32_t>(out.size());
  out += central;
  put32(out, kEndSig);
  put16(out, 0);
  put16(out, 0);
  put16(out, static_cast<uint32_t>(members.size()));
  put16(out, static_cast<uint32_t>(members.size()));
  put32(out, static_cast<uint32_t>(central.size()));
  put32(out, dir_offset);
  put16(out, 0);
  return out;
}

}  // namespace cvtocc
