#include "cvtocc/data/manifest.h"

#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "fixture_dataset.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

TEST(Manifest, RoundTrip) {
  const auto dir = test::temp_dir();
  const Manifest m = test::write_fixture_dataset(dir, LabelFormat::Occ3dWaymo);
  EXPECT_EQ(m.scenes.size(), 3u);
  EXPECT_EQ(m.num_frames("train"), 12);
  EXPECT_EQ(m.num_frames("val"), 6);
  EXPECT_EQ(m.scenes_of("val").front()->name, "scene2");
  EXPECT_EQ(m.root, dir);
  const Frame& f = m.scene("scene1").frames[3];
  EXPECT_EQ(f.index, 3);
  EXPECT_NEAR(f.ego2global.translation().x, 104.5, 1e-12);
  EXPECT_EQ(f.cameras[1].height, 48);
  EXPECT_EQ(m.resolve(f.label), dir / "voxel04/scene1/3_04.npz");
  // Saving what was loaded gives the same text.
  EXPECT_EQ(manifest_to_json(m), read_text_file(dir / "manifest.json"));
}

TEST(Manifest, ValidationErrorsNameThePlace) {
  const auto dir = test::temp_dir();
  test::write_fixture_dataset(dir, LabelFormat::Occ3dWaymo, 2);
  const auto base = nlohmann::json::parse(read_text_file(dir / "manifest.json"));
  auto check = [&](const std::function<void(nlohmann::json&)>& edit, const std::string& expect) {
    auto j = base;
    edit(j);
    const std::string msg = test::error_message([&] { parse_manifest(j.dump(), "m.json", dir); });
    EXPECT_NE(msg.find(expect), std::string::npos) << msg;
  };
  check([](auto& j) { j["version"] = 2; }, "m.json: version: this cvtocc reads version 1, got 2");
  check([](auto& j) { j.erase("cameras"); }, "m.json: cameras: missing");
  check([](auto& j) { j["scenes"][1]["name"] = "scene0"; }, "m.json: scenes[1]: name: duplicate scene name 'scene0'");
  check([](auto& j) { j["scenes"][0]["frames"][1]["index"] = 0; },
        "m.json: scene scene0 frame #1: index: frames must be in increasing index order");
  check([](auto& j) { j["scenes"][0]["frames"][0]["cameras"].erase(1); },
        "m.json: scene scene0 frame #0: cameras: expected 2 cameras");
  check([](auto& j) { j["scenes"][0]["frames"][1]["ego2global"][0] = 2.0; },
        "m.json: scene scene0 frame #1: ego2global: not a rotation matrix");
  check([](auto& j) { j["grid"]["voxel_size"] = {0.3, 0.8, 0.8}; }, "m.json: grid: voxel size 0.3 does not divide");
  check([](auto& j) { j["label_format"] = "kitti"; }, "expected occ3d-waymo or occ3d-nuscenes, got 'kitti'");
  check([](auto& j) { j["scenes"][0]["frames"][0]["cameras"][0]["image_size"] = {0, 10}; },
        "camera FRONT: image_size: expected positive [width, height]");
  // Found by the manifest fuzzer: an empty list passed the length check of a list without alternative length
  // (and was then indexed), and a size beyond int64 was converted before its check.
  check([](auto& j) { j["scenes"][0]["frames"][0]["cameras"][0]["image_size"] = nlohmann::json::array(); },
        "camera FRONT: image_size: expected a list of 2 numbers");
  check([](auto& j) { j["scenes"][0]["frames"][0]["cameras"][0]["image_size"] = {1e30, 10}; },
        "camera FRONT: image_size: expected positive [width, height]");
  check([](auto& j) { j["scenes"][0]["frames"][0]["cameras"][0]["image_size"] = {640.5, 480}; },
        "camera FRONT: image_size: expected positive [width, height]");
  check([](auto& j) { j["free_label"] = 0; }, "m.json: free_label: must be the last class (15 of 16 names), got 0");
  check([](auto& j) { j["free_label"] = 16; }, "m.json: free_label: must index into classes (16 names)");
  {
    // JSON has no infinity; an overflowing literal is refused by the parser, naming the file.
    auto j = base;
    j["grid"]["voxel_size"][0] = 123456.5;
    std::string text = j.dump();
    text.replace(text.find("123456.5"), 8, "1e999");
    const std::string msg = test::error_message([&] { parse_manifest(text, "m.json", dir); });
    EXPECT_NE(msg.find("m.json: not valid JSON"), std::string::npos) << msg;
    EXPECT_NE(msg.find("number overflow parsing '1e999'"), std::string::npos) << msg;
  }
  EXPECT_NE(test::error_message([&] { parse_manifest("{", "m.json", dir); }).find("m.json: not valid JSON"),
            std::string::npos);
  EXPECT_NE(test::error_message([&] { load_manifest(dir / "nowhere"); }).find("no such dataset folder or manifest file"),
            std::string::npos);
}

}  // namespace
}  // namespace cvtocc
