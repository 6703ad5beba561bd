#include "cvtocc/core/config.h"

#include <fstream>

#include <gtest/gtest.h>

#include "cvtocc/core/config_yaml.h"
#include "cvtocc/core/error.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

enum class Fusion { None, CostVolume, WarpConcat };
const std::vector<std::pair<const char*, Fusion>> kFusionNames = {
    {"none", Fusion::None}, {"cost_volume", Fusion::CostVolume}, {"warp_concat", Fusion::WarpConcat}};

struct InnerConfig {
  int64_t channels = 16;
  std::vector<double> scales{0.8, 1.0, 1.2};
  std::array<double, 3> voxel{0.4, 0.4, 0.4};
  void visit(ConfigVisitor& v) {
    field(v, "channels", channels, "feature channels");
    field(v, "scales", scales, "line-of-sight scales");
    field(v, "voxel", voxel, "voxel size");
    v.check(channels > 0, "channels", "must be positive");
  }
};

struct TestConfig {
  std::string name = "default";
  bool flag = false;
  int count = 3;
  double rate = 4e-4;
  std::vector<int64_t> offsets{30, 25, 20};
  std::vector<std::string> cameras{"FRONT"};
  Fusion fusion = Fusion::CostVolume;
  InnerConfig inner;
  void visit(ConfigVisitor& v) {
    field(v, "name", name, "run name");
    field(v, "flag", flag, "a switch");
    field(v, "count", count, "how many");
    field(v, "rate", rate, "learning rate");
    field(v, "offsets", offsets, "history offsets");
    field(v, "cameras", cameras, "camera names");
    enum_field(v, "fusion", fusion, kFusionNames, "temporal fusion");
    field(v, "inner", inner, "nested options");
  }
};

void write(const std::filesystem::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

TestConfig from_text(const std::string& yaml, const std::vector<std::string>& sets = {}) {
  ConfigDocument doc = ConfigDocument::parse(yaml, "test.yaml");
  doc.set_all(sets);
  TestConfig cfg;
  fill_config(doc, cfg);
  return cfg;
}

TEST(Config, EmptyDocumentKeepsDefaults) {
  const TestConfig cfg = from_text("");
  EXPECT_EQ(cfg.name, "default");
  EXPECT_EQ(cfg.count, 3);
  EXPECT_DOUBLE_EQ(cfg.rate, 4e-4);
  EXPECT_EQ(cfg.offsets, (std::vector<int64_t>{30, 25, 20}));
  EXPECT_EQ(cfg.fusion, Fusion::CostVolume);
  EXPECT_EQ(cfg.inner.channels, 16);
}

TEST(Config, FillsEveryType) {
  const TestConfig cfg = from_text(
      "name: tiny\nflag: true\ncount: 7\nrate: 1.5e-3\noffsets: [5, 0]\ncameras: [FRONT, SIDE_LEFT]\n"
      "fusion: warp_concat\ninner:\n  channels: 8\n  scales: [1]\n  voxel: [1.6, 1.6, 0.8]\n");
  EXPECT_EQ(cfg.name, "tiny");
  EXPECT_TRUE(cfg.flag);
  EXPECT_EQ(cfg.count, 7);
  EXPECT_DOUBLE_EQ(cfg.rate, 1.5e-3);
  EXPECT_EQ(cfg.offsets, (std::vector<int64_t>{5, 0}));
  EXPECT_EQ(cfg.cameras, (std::vector<std::string>{"FRONT", "SIDE_LEFT"}));
  EXPECT_EQ(cfg.fusion, Fusion::WarpConcat);
  EXPECT_EQ(cfg.inner.channels, 8);
  EXPECT_EQ(cfg.inner.scales, (std::vector<double>{1.0}));
  EXPECT_DOUBLE_EQ(cfg.inner.voxel[0], 1.6);
  EXPECT_DOUBLE_EQ(cfg.inner.voxel[2], 0.8);
}

TEST(Config, BaseChainMergesMappingsAndReplacesLists) {
  const auto dir = test::temp_dir();
  std::filesystem::create_directories(dir / "base");
  write(dir / "base" / "root.yaml", "name: root\ncount: 1\noffsets: [1, 2, 3]\ninner:\n  channels: 4\n  scales: [2]\n");
  write(dir / "base" / "mid.yaml", "_base_: root.yaml\ncount: 2\ninner:\n  channels: 5\n");
  write(dir / "leaf.yaml", "_base_: base/mid.yaml\noffsets: [9]\nflag: true\n");
  const auto cfg = load_config<TestConfig>(dir / "leaf.yaml");
  EXPECT_EQ(cfg.name, "root");                            // from root
  EXPECT_EQ(cfg.count, 2);                                // mid overrides root
  EXPECT_EQ(cfg.offsets, (std::vector<int64_t>{9}));      // leaf replaces the list
  EXPECT_TRUE(cfg.flag);                                  // leaf only
  EXPECT_EQ(cfg.inner.channels, 5);                       // nested merge: mid
  EXPECT_EQ(cfg.inner.scales, (std::vector<double>{2}));  // nested merge keeps root's sibling
}

TEST(Config, BaseListAndDelete) {
  const auto dir = test::temp_dir();
  write(dir / "a.yaml", "name: a\ninner:\n  channels: 4\n  scales: [2]\n");
  write(dir / "b.yaml", "count: 9\nname: b\n");
  write(dir / "c.yaml", "_base_: [a.yaml, b.yaml]\ninner:\n  _delete_: true\n  channels: 6\n");
  const auto cfg = load_config<TestConfig>(dir / "c.yaml");
  EXPECT_EQ(cfg.name, "b");  // later bases win
  EXPECT_EQ(cfg.count, 9);
  EXPECT_EQ(cfg.inner.channels, 6);
  EXPECT_EQ(cfg.inner.scales, (std::vector<double>{0.8, 1.0, 1.2}));  // a's scales deleted -> default
}

TEST(Config, SetOverridesScalarsListsAndNewSections) {
  const TestConfig cfg = from_text("count: 1\n", {"count=5", "inner.scales=[0.9, 1.1]", "name=hello world",
                                                  "fusion=none", "inner.voxel=[0.5,0.5,0.5]"});
  EXPECT_EQ(cfg.count, 5);
  EXPECT_EQ(cfg.inner.scales, (std::vector<double>{0.9, 1.1}));
  EXPECT_EQ(cfg.name, "hello world");
  EXPECT_EQ(cfg.fusion, Fusion::None);
  EXPECT_DOUBLE_EQ(cfg.inner.voxel[1], 0.5);
}

// A reader of an older schema looks keys up and drops the ones that schema wrote but never read: a lookup never
// inserts a key, and erasing takes a value or a whole section, the keys under it gone from the fill too.
TEST(Config, ScalarHasAndEraseWalkDottedKeys) {
  ConfigDocument doc = ConfigDocument::parse("a:\n  b:\n    c: 3\n  d: text\nlist: [1, 2]\n", "t.yaml");
  EXPECT_EQ(doc.scalar("a.d"), "text");
  EXPECT_EQ(doc.scalar("a.b.c"), "3");
  EXPECT_EQ(doc.scalar("a.b"), "");      // a section, not a scalar
  EXPECT_EQ(doc.scalar("list"), "");     // a list
  EXPECT_EQ(doc.scalar("a.x.y"), "");    // absent
  EXPECT_TRUE(doc.has("a.b"));
  EXPECT_FALSE(doc.has("a.x"));
  EXPECT_FALSE(doc.has("a.d.e"));        // below a value
  EXPECT_FALSE(doc.has("a.x"));          // the lookups inserted nothing
  doc.erase("a.b");
  EXPECT_FALSE(doc.has("a.b"));
  EXPECT_FALSE(doc.has("a.b.c"));
  EXPECT_TRUE(doc.has("a.d"));
  doc.erase("a.nothing");                // absent: nothing happens
  doc.erase("list");
  EXPECT_FALSE(doc.has("list"));
  // What is left fills a struct that knows only `a.d`: the erased keys are not reported as unknown.
  std::string d;
  doc.fill([&d](ConfigVisitor& v) {
    v.section("a", [&d](ConfigVisitor& a) { a.value("d", d, "a string"); }, "a section");
  });
  EXPECT_EQ(d, "text");
}

TEST(Config, MalformedSetIsAUsageError) {
  ConfigDocument doc;
  for (const char* bad : {"count", "=3", "count=", "inner..channels=3", "a.=1"}) {
    try {
      doc.set(bad);
      ADD_FAILURE() << bad;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::Usage) << bad;
      EXPECT_NE(std::string(e.what()).find("--set"), std::string::npos) << e.what();
    }
  }
  ConfigDocument scalar = ConfigDocument::parse("count: 1\n", "t.yaml");
  EXPECT_THROW(scalar.set("count.x=2"), Error);
}

TEST(Config, UnknownKeysNameTheFileAndKey) {
  const auto dir = test::temp_dir();
  write(dir / "base.yaml", "inner:\n  chanels: 4\n");
  write(dir / "leaf.yaml", "_base_: base.yaml\n");
  const std::string msg = test::error_message([&] { load_config<TestConfig>(dir / "leaf.yaml"); });
  EXPECT_NE(msg.find("base.yaml"), std::string::npos) << msg;  // the file that set the key
  EXPECT_NE(msg.find("unknown key 'inner.chanels'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("channels"), std::string::npos) << msg;  // the known keys are listed

  const std::string top = test::error_message([] { from_text("nmae: x\n"); });
  EXPECT_NE(top.find("test.yaml: unknown key 'nmae'"), std::string::npos) << top;

  const std::string set = test::error_message([] { from_text("", {"inner.bogus=1"}); });
  EXPECT_NE(set.find("--set: unknown key 'inner.bogus'"), std::string::npos) << set;
}

// Each YAML text fails to fill TestConfig with exactly the expected one-line message.
struct ParseErrorCase {
  const char* yaml;
  const char* expect;
};
void expect_parse_errors(const std::vector<ParseErrorCase>& cases) {
  for (const auto& c : cases) {
    const std::string msg = test::error_message([&] { from_text(c.yaml); });
    EXPECT_EQ(msg, c.expect) << c.yaml;
  }
}

TEST(Config, WrongTypesAreRejected) {
  expect_parse_errors({
      {"rate: fast\n", "test.yaml: rate: expected a number, got 'fast'"},
      {"count: 3.5\n", "test.yaml: count: expected an integer, got '3.5'"},
      {"flag: maybe\n", "test.yaml: flag: expected true or false, got 'maybe'"},
      {"offsets: 5\n", "test.yaml: offsets: expected a list of integers, got '5'"},
      {"offsets: [1, x]\n", "test.yaml: offsets: item 1: expected integers, got 'x'"},
      {"inner: 3\n", "test.yaml: inner: expected a mapping of keys, got '3'"},
      {"name: [a]\n", "test.yaml: name: expected a string, got a list"},
      {"rate:\n", "test.yaml: rate: expected a number, got null"},
      {"fusion: stereo\n", "test.yaml: fusion: expected one of none, cost_volume, warp_concat, got 'stereo'"},
      {"inner:\n  voxel: [1, 2]\n", "test.yaml: inner.voxel: expected a list of 3 numbers, got 2"},
      {"inner:\n  channels: 0\n", "test.yaml: inner.channels: must be positive"},
      {"count: 99999999999\n", "test.yaml: count: value 99999999999 does not fit a 32-bit integer"},
      // Non-finite numbers: YAML's spellings, strtod's and an overflow.
      {"rate: .inf\n", "test.yaml: rate: expected a finite number, got '.inf'"},
      {"rate: -.inf\n", "test.yaml: rate: expected a finite number, got '-.inf'"},
      {"rate: .nan\n", "test.yaml: rate: expected a finite number, got '.nan'"},
      {"rate: nan\n", "test.yaml: rate: expected a finite number, got 'nan'"},
      {"rate: 1e999\n", "test.yaml: rate: expected a finite number, got '1e999'"},
      {"inner:\n  scales: [0.8, .nan, .inf]\n", "test.yaml: inner.scales: item 1: expected a finite number, got '.nan'"},
      {"inner:\n  voxel: [1, 2, -inf]\n", "test.yaml: inner.voxel: item 2: expected a finite number, got '-inf'"},
  });
}

TEST(Config, DuplicateKeysAndSelfContainingAliasesAreRejected) {
  expect_parse_errors({
      {"rate: 1\nrate: 2\n", "test.yaml: duplicate key 'rate' at line 2"},
      {"name: a\ninner:\n  channels: 1\n  channels: 2\n", "test.yaml: duplicate key 'inner.channels' at line 4"},
      {"inner: {channels: 1, scales: [1], channels: 1}\n", "test.yaml: duplicate key 'inner.channels' at line 1"},
      {"offsets: &a [1, *a]\n", "test.yaml: offsets[1] contains itself (a YAML alias to its own anchor) at line 1"},
      {"inner: &i {channels: *i}\n", "test.yaml: inner.channels contains itself (a YAML alias to its own anchor) at line 1"},
      {"? [a]\n: 1\n", "test.yaml: the top level: expected scalar keys, got a list at line 1"},
  });
  // An alias that does not contain itself is an ordinary value.
  const auto cfg = from_text("offsets: &o [4, 5]\ninner:\n  scales: *o\n");
  EXPECT_EQ(cfg.inner.scales, (std::vector<double>{4, 5}));
  // The same checks for --set values, as usage errors.
  try {
    from_text("", {"inner={channels: 1, channels: 2}"});
    ADD_FAILURE() << "a duplicate key in --set was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::Usage);
    EXPECT_EQ(std::string(e.what()), "--set inner={channels: 1, channels: 2}: duplicate key 'inner.channels' at line 1");
  }
}

TEST(Config, InheritanceCyclesAndMissingFiles) {
  const auto dir = test::temp_dir();
  write(dir / "a.yaml", "_base_: b.yaml\n");
  write(dir / "b.yaml", "_base_: a.yaml\n");
  const std::string cycle = test::error_message([&] { load_config<TestConfig>(dir / "a.yaml"); });
  EXPECT_NE(cycle.find("_base_ inheritance cycle: a.yaml -> b.yaml -> a.yaml"), std::string::npos) << cycle;

  write(dir / "c.yaml", "_base_: nowhere.yaml\n");
  const std::string missing = test::error_message([&] { load_config<TestConfig>(dir / "c.yaml"); });
  EXPECT_NE(missing.find("c.yaml: _base_ file not found"), std::string::npos) << missing;
  EXPECT_NE(missing.find("nowhere.yaml"), std::string::npos) << missing;

  const std::string none = test::error_message([&] { load_config<TestConfig>(dir / "absent.yaml"); });
  EXPECT_NE(none.find("absent.yaml: config file not found"), std::string::npos) << none;

  write(dir / "bad.yaml", "name: [unclosed\n");
  const std::string syntax = test::error_message([&] { load_config<TestConfig>(dir / "bad.yaml"); });
  EXPECT_NE(syntax.find("bad.yaml: invalid YAML at line"), std::string::npos) << syntax;

  write(dir / "list.yaml", "- 1\n- 2\n");
  const std::string top = test::error_message([&] { load_config<TestConfig>(dir / "list.yaml"); });
  EXPECT_NE(top.find("list.yaml: expected a mapping of keys at the top level"), std::string::npos) << top;
}

TEST(Config, YamlRoundTripWithDocs) {
  TestConfig cfg = from_text("name: 'needs: quoting'\nrate: 0.1\noffsets: []\ninner:\n  scales: [0.85, 1.15]\n");
  const std::string yaml = to_yaml(cfg);
  EXPECT_NE(yaml.find("rate: 0.1  # learning rate"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("fusion: cost_volume  # temporal fusion (none | cost_volume | warp_concat)"),
            std::string::npos)
      << yaml;
  EXPECT_NE(yaml.find("inner:  # nested options\n  channels: 16"), std::string::npos) << yaml;
  const TestConfig back = from_text(yaml);
  EXPECT_TRUE(config_equal(cfg, back)) << yaml;
  EXPECT_EQ(back.name, "needs: quoting");
  EXPECT_TRUE(back.offsets.empty());
  // Without docs: no comments at all.
  EXPECT_EQ(to_yaml(cfg, false).find('#'), std::string::npos);
  TestConfig other = cfg;
  other.inner.channels = 17;
  EXPECT_FALSE(config_equal(cfg, other));
}

TEST(Config, DocumentRecordsFilesBasesFirst) {
  const auto dir = test::temp_dir();
  write(dir / "a.yaml", "count: 1\n");
  write(dir / "b.yaml", "_base_: a.yaml\n");
  const auto doc = ConfigDocument::load(dir / "b.yaml");
  ASSERT_EQ(doc.files().size(), 2u);
  EXPECT_NE(doc.files()[0].find("a.yaml"), std::string::npos);
  EXPECT_NE(doc.files()[1].find("b.yaml"), std::string::npos);
}

}  // namespace
}  // namespace cvtocc
