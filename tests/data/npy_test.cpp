#include "cvtocc/data/npy.h"

#include <cstdlib>
#include <cstring>
#include <fstream>

#include <gtest/gtest.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/random.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

const std::filesystem::path kGolden = std::filesystem::path(CVTOCC_SOURCE_DIR) / "tests/data/golden";

TEST(Npy, ReadsNumpyWrittenFiles) {
  // Values as tools/make_npy_golden.py writes them.
  const auto a = load_npy(kGolden / "c_order_f32.npy");
  ASSERT_EQ(a.sizes(), (std::vector<int64_t>{2, 3, 4}));
  EXPECT_EQ(a.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(torch::equal(a, torch::arange(24, torch::kFloat32).view({2, 3, 4}) * 0.5 - 3.0));

  const auto f = load_npy(kGolden / "fortran_i64.npy");
  ASSERT_EQ(f.sizes(), (std::vector<int64_t>{2, 3}));
  EXPECT_TRUE(f.is_contiguous());
  EXPECT_TRUE(torch::equal(f, torch::arange(6, torch::kInt64).view({2, 3}) * 7 - 5));

  const auto be = load_npy(kGolden / "big_endian_f64.npy");
  EXPECT_EQ(be.scalar_type(), torch::kFloat64);
  EXPECT_DOUBLE_EQ(be[0].item<double>(), 1.5);
  EXPECT_DOUBLE_EQ(be[1].item<double>(), -2.25);
  EXPECT_DOUBLE_EQ(be[2].item<double>(), 1e10);

  const auto b = load_npy(kGolden / "bool.npy");
  EXPECT_EQ(b.scalar_type(), torch::kBool);
  EXPECT_TRUE(b[0][0].item<bool>());
  EXPECT_FALSE(b[0][1].item<bool>());
}

TEST(Npz, ReadsNumpySavezAndSavezCompressed) {
  const auto labels = (torch::arange(60, torch::kInt64).view({5, 4, 3}) % 24).to(torch::kUInt8);
  const auto mask = torch::arange(60, torch::kInt64).view({5, 4, 3}) % 3 == 0;
  for (const char* name : {"savez.npz", "savez_compressed.npz"}) {
    const auto npz = NpzReader::open(kGolden / name);
    EXPECT_TRUE(torch::equal(npz.get("voxel_label", {5, 4, 3}, {torch::kUInt8}), labels)) << name;
    EXPECT_TRUE(torch::equal(npz.get("infov"), mask)) << name;
  }
  EXPECT_TRUE(torch::equal(NpzReader::open(kGolden / "savez.npz").get("i32"), torch::tensor({-1, 2, 3}, torch::kInt32)));
  EXPECT_EQ(NpzReader::open(kGolden / "savez_compressed.npz").keys(),
            (std::vector<std::string>{"voxel_label", "infov", "f64"}));
}

TEST(Npy, RoundTripEveryDtypeAndShape) {
  const auto dir = test::temp_dir();
  torch::manual_seed(3);
  const std::vector<torch::Tensor> cases = {
      torch::rand({3, 5, 2}) > 0.5,
      torch::randint(0, 255, {7}, torch::kUInt8),
      torch::randint(-1000, 1000, {2, 1, 4}, torch::kInt32),
      torch::randint(-100000, 100000, {0, 3}, torch::kInt64),
      torch::randn({4, 4}),
      torch::randn({2, 3, 4, 5}, torch::kFloat64),
      torch::tensor(3.5),                        // 0-d
      torch::randn({4, 6}).t(),                  // non-contiguous input
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const auto p = dir / ("a" + std::to_string(i) + ".npy");
    save_npy(p, cases[i]);
    const auto back = load_npy(p);
    EXPECT_EQ(back.sizes(), cases[i].sizes()) << i;
    EXPECT_EQ(back.scalar_type(), cases[i].scalar_type()) << i;
    EXPECT_TRUE(torch::equal(back, cases[i])) << i;
  }
  for (bool compress : {false, true}) {
    const auto p = dir / (compress ? "c.npz" : "s.npz");
    save_npz(p, {{"x", cases[4]}, {"mask", cases[0]}, {"empty", cases[3]}}, compress);
    const auto npz = NpzReader::open(p);
    EXPECT_EQ(npz.keys(), (std::vector<std::string>{"x", "mask", "empty"}));
    EXPECT_TRUE(torch::equal(npz.get("x"), cases[4]));
    EXPECT_TRUE(torch::equal(npz.get("mask"), cases[0]));
    EXPECT_EQ(npz.get("empty").sizes(), (std::vector<int64_t>{0, 3}));
  }
}

TEST(Npz, NumpyReadsWhatWeWrite) {
  const auto dir = test::temp_dir();
  const auto p = dir / "ours.npz";
  save_npz(p, {{"semantics", torch::arange(24, torch::kInt64).view({2, 3, 4}).to(torch::kUInt8)},
               {"w", torch::tensor({0.5, -1.25}, torch::kFloat64)},
               {"m", torch::tensor({true, false})}});
  const std::string script =
      "import numpy as np, sys; d = np.load(sys.argv[1]); "
      "assert d['semantics'].dtype == np.uint8 and d['semantics'].shape == (2, 3, 4); "
      "assert (d['semantics'].ravel() == np.arange(24)).all(); "
      "assert list(d['w']) == [0.5, -1.25] and d['m'].dtype == bool and list(d['m']) == [True, False]";
  const std::string cmd = "/usr/bin/python3 -c \"" + script + "\" " + p.string();
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
}

TEST(Npy, BadFilesNameTheFileAndTheProblem) {
  const auto good = serialize_npy(torch::arange(10, torch::kInt32));
  struct Case {
    std::string bytes;
    std::string expect;
  };
  std::string bad_dtype = good;
  bad_dtype.replace(bad_dtype.find("<i4"), 3, "<c8");
  std::string bad_key = good;
  bad_key.replace(bad_key.find("descr"), 5, "dascr");
  const Case cases[] = {
      {"hello", "x.npy: not a .npy array (bad magic)"},
      {good.substr(0, good.size() - 4), "x.npy: expected 40 bytes of data for shape (10,) <i4, got 36 (truncated)"},
      {good + "zz", "x.npy: expected 40 bytes of data for shape (10,) <i4, got 42"},
      {good.substr(0, 30), "x.npy: truncated .npy header"},
      {bad_dtype, "x.npy: unsupported dtype '<c8' (expected bool, uint8, int32, int64, float32 or float64)"},
      {bad_key, "x.npy: bad .npy header: unexpected header key 'dascr'"},
  };
  for (const auto& c : cases) {
    EXPECT_EQ(test::error_message([&] { parse_npy(c.bytes, "x.npy"); }), c.expect);
  }
}

TEST(Npz, BadArchivesNameTheFileAndMember) {
  const std::string good = serialize_npz({{"voxel_label", torch::zeros({4, 4, 2}, torch::kUInt8)}}, true);
  const auto npz = NpzReader::from_bytes(good, "f_04.npz");
  EXPECT_EQ(test::error_message([&] { npz.get("infov"); }), "f_04.npz: no array 'infov' (has: voxel_label)");
  EXPECT_EQ(test::error_message([&] { npz.get("voxel_label", {200, 200, 16}, {}); }),
            "f_04.npz: member voxel_label: expected shape (200, 200, 16), got (4, 4, 2)");
  EXPECT_EQ(test::error_message([&] { npz.get("voxel_label", {}, {torch::kInt64}); }),
            "f_04.npz: member voxel_label: expected dtype Long, got Byte");
  EXPECT_EQ(test::error_message([&] { NpzReader::from_bytes(good.substr(0, good.size() / 2), "f_04.npz"); }),
            "f_04.npz: not a ZIP archive (no end of central directory)");
  std::string flipped = good;
  flipped[60] = static_cast<char>(flipped[60] ^ 0x5a);  // inside the compressed data
  const std::string msg = test::error_message([&] { NpzReader::from_bytes(flipped, "f_04.npz").get("voxel_label"); });
  EXPECT_EQ(msg.rfind("f_04.npz: member voxel_label.npy: ", 0), 0u) << msg;
  const auto dir = test::temp_dir();
  EXPECT_NE(test::error_message([&] { NpzReader::open(dir / "missing.npz"); }).find("missing.npz: cannot open"),
            std::string::npos);
}

/// Deterministic mutation fuzzing: a damaged archive must give an input Error (or, rarely, still parse),
/// never crash or hang. Runs the reader over flipped bytes, truncations and splices of a real archive.
TEST(Npz, MutationFuzzNeverCrashes) {
  const std::string good = serialize_npz(
      {{"voxel_label", torch::randint(0, 24, {6, 5, 4}, torch::kUInt8)}, {"infov", torch::rand({6, 5, 4}) > 0.3}}, true);
  const std::string stored = serialize_npz({{"a", torch::arange(17, torch::kFloat64)}}, false);
  Rng rng(2024);
  int errors = 0, parsed = 0;
  for (int n = 0; n < 4000; ++n) {
    std::string b = (n % 2) ? good : stored;
    switch (rng.below(4)) {
      case 0:  // flip 1..4 bytes
        for (uint64_t k = 0, m = 1 + rng.below(4); k < m; ++k) b[rng.below(b.size())] ^= static_cast<char>(1 + rng.below(255));
        break;
      case 1:  // truncate
        b.resize(rng.below(b.size()));
        break;
      case 2:  // overwrite a 4-byte field with an extreme value
        {
          const uint64_t at = rng.below(b.size() - 4);
          const uint32_t v = rng.below(2) ? 0xffffffffu : static_cast<uint32_t>(rng.below(1u << 31));
          std::memcpy(&b[at], &v, 4);
        }
        break;
      default:  // splice in garbage
        b.insert(rng.below(b.size()), std::string(1 + rng.below(64), static_cast<char>(rng.below(256))));
    }
    try {
      const auto npz = NpzReader::from_bytes(b, "fuzz.npz");
      for (const auto& k : npz.keys()) npz.get(k);
      ++parsed;
    } catch (const Error&) {
      ++errors;
    }
  }
  EXPECT_GT(errors, 3000);
  EXPECT_EQ(errors + parsed, 4000);
}

/// Inputs the fuzzer turned up while the reader was written; each once crashed or hung an earlier draft.
TEST(Npz, FuzzRegressions) {
  const std::string good = serialize_npz({{"a", torch::arange(5, torch::kInt64)}}, true);
  // 1. central directory entry count far above what the directory can hold (allocation blow-up).
  std::string many = good;
  const size_t eocd = many.rfind(std::string("PK\x05\x06", 4));
  for (int at : {8, 10}) {  // entries on this disk, entries in total
    many[eocd + at] = static_cast<char>(0xff);
    many[eocd + at + 1] = static_cast<char>(0xfe);
  }
  EXPECT_EQ(test::error_message([&] { NpzReader::from_bytes(many, "r1.npz"); }),
            "r1.npz: central directory holds fewer entries than it claims");
  // 2. a huge uncompressed size in the central directory (allocation before validation).
  std::string huge = good;
  const size_t cd = huge.find(std::string("PK\x01\x02", 4));
  const uint32_t big = 0xfffffff0u;
  std::memcpy(&huge[cd + 24], &big, 4);
  EXPECT_NE(test::error_message([&] { NpzReader::from_bytes(huge, "r2.npz").get("a"); })
                .find("r2.npz: member a.npy: implausible uncompressed size 4294967280"),
            std::string::npos);
  // 3. a shape whose element count overflows int64.
  std::string npy = serialize_npy(torch::zeros({1}, torch::kUInt8));
  npy.replace(npy.find("(1,)"), 4, "(99999999999, 99999999999)");
  EXPECT_NE(test::error_message([&] { parse_npy(npy, "r3.npy"); }).find("r3.npy:"), std::string::npos);
}

}  // namespace
}  // namespace cvtocc
