#include "cvtocc/data/safetensors.h"

#include <cstring>
#include <fstream>

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
#include "cvtocc/core/random.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

TEST(Safetensors, RoundTripWithMetadata) {
  const auto dir = test::temp_dir();
  torch::manual_seed(1);
  const NamedTensors tensors = {
      {"pts_bbox_head.bev_embedding.weight", torch::randn({6, 4})},
      {"img_backbone.bn1.num_batches_tracked", torch::tensor(7, torch::kInt64)},
      {"half", torch::randn({3}).to(torch::kFloat16)},
      {"bf", torch::randn({2, 2}).to(torch::kBFloat16)},
      {"f64", torch::randn({5}, torch::kFloat64)},
      {"i32", torch::tensor({1, -2}, torch::kInt32)},
      {"u8", torch::tensor({3, 250}, torch::kUInt8)},
      {"mask", torch::tensor({true, false, true})},
      {"empty", torch::zeros({0, 3})},
  };
  save_safetensors(dir / "w.safetensors", tensors, {{"format", "pt"}, {"source", "test"}});
  const auto back = load_safetensors(dir / "w.safetensors");
  ASSERT_EQ(back.tensors.size(), tensors.size());
  for (size_t i = 0; i < tensors.size(); ++i) {
    EXPECT_EQ(back.tensors[i].first, tensors[i].first);
    EXPECT_EQ(back.tensors[i].second.scalar_type(), tensors[i].second.scalar_type());
    EXPECT_TRUE(torch::equal(back.tensors[i].second, tensors[i].second)) << tensors[i].first;
  }
  EXPECT_EQ(back.metadata.at("source"), "test");
}

// The metadata alone, from the header, as parse_safetensors reads it; bad headers are one line naming the file.
TEST(Safetensors, MetadataFromTheHeaderAlone) {
  const auto dir = test::temp_dir();
  save_safetensors(dir / "w.safetensors", {{"w", torch::randn({64, 64})}}, {{"cvtocc_commit", "abc123"}, {"k", "v"}});
  const auto meta = load_safetensors_metadata(dir / "w.safetensors");
  EXPECT_EQ(meta, load_safetensors(dir / "w.safetensors").metadata);
  EXPECT_EQ(meta.at("cvtocc_commit"), "abc123");
  save_safetensors(dir / "plain.safetensors", {{"w", torch::ones({2})}});
  EXPECT_TRUE(load_safetensors_metadata(dir / "plain.safetensors").empty());
  const std::string good = serialize_safetensors({{"w", torch::ones({4})}}, {{"a", "b"}});
  uint64_t n = 0;
  std::memcpy(&n, good.data(), 8);
  const auto file = (dir / "cut.safetensors").string();
  for (const size_t keep : {size_t{3}, size_t{8 + n / 2}}) {
    { std::ofstream(file, std::ios::binary) << good.substr(0, keep); }
    const auto msg = test::error_message([&] { load_safetensors_metadata(file); });
    EXPECT_EQ(msg.rfind(file + ": ", 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
  EXPECT_NE(test::error_message([&] { load_safetensors_metadata(dir / "missing.safetensors"); }).find("missing.safetensors"),
            std::string::npos);
}

TEST(Safetensors, HeaderLayoutIsTheStandardOne) {
  const std::string bytes = serialize_safetensors({{"a", torch::tensor({1.0f, 2.0f})}});
  uint64_t n = 0;
  std::memcpy(&n, bytes.data(), 8);
  EXPECT_EQ(n % 8, 0u);
  const std::string header = bytes.substr(8, n);
  EXPECT_NE(header.find("\"a\":{\"data_offsets\":[0,8],\"dtype\":\"F32\",\"shape\":[2]}"), std::string::npos) << header;
  float v[2];
  std::memcpy(v, bytes.data() + 8 + n, 8);
  EXPECT_EQ(v[1], 2.0f);
}

TEST(Safetensors, BadFilesAreClearErrors) {
  const std::string good = serialize_safetensors({{"w", torch::ones({4})}});
  EXPECT_EQ(test::error_message([&] { parse_safetensors("abc", "w.st"); }), "w.st: not a safetensors file (3 bytes)");
  EXPECT_NE(test::error_message([&] { parse_safetensors(good.substr(0, good.size() - 4), "w.st"); })
                .find("w.st: tensor 'w': data_offsets [0, 16] outside the data (12 bytes; truncated file?)"),
            std::string::npos);
  std::string bad_json = good;
  bad_json[9] = '[';
  EXPECT_NE(test::error_message([&] { parse_safetensors(bad_json, "w.st"); }).find("w.st: safetensors header"),
            std::string::npos);
  std::string long_header = good;
  long_header[7] = 0x7f;
  EXPECT_NE(test::error_message([&] { parse_safetensors(long_header, "w.st"); }).find("header length"), std::string::npos);
  EXPECT_THROW(serialize_safetensors({{"a", torch::ones(1)}, {"a", torch::ones(1)}}), Error);
}

TEST(Safetensors, MutationFuzzNeverCrashes) {
  const std::string good = serialize_safetensors({{"a", torch::randn({3, 4})}, {"b", torch::arange(5)}});
  Rng rng(11);
  int outcomes = 0;
  for (int n = 0; n < 3000; ++n) {
    std::string b = good;
    if (rng.below(2)) {
      b[rng.below(b.size())] ^= static_cast<char>(1 + rng.below(255));
    } else {
      b.resize(rng.below(b.size()));
    }
    try {
      parse_safetensors(b, "fuzz.safetensors");
    } catch (const Error&) {
    }
    ++outcomes;
  }
  EXPECT_EQ(outcomes, 3000);
}

}  // namespace
}  // namespace cvtocc
