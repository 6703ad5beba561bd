// A small dataset folder written by the tests: Waymo-style (two cameras, the second shorter, *_04.npz labels)
// or nuScenes-style (labels.npz), 2 train scenes + 1 val scene of a few frames on a 20 x 20 x 4 grid.
#pragma once

#include <filesystem>
#include <fstream>

#include <opencv2/core/mat.hpp>

#include "cvtocc/data/manifest.h"
#include "cvtocc/data/npy.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/data/png_writer.h"

namespace cvtocc::test {

inline Camera fixture_camera(double yaw, int64_t width, int64_t height) {
  Camera c;
  c.intrinsics = Mat4::from_3x3({50, 0, width / 2.0, 0, 50, 32, 0, 0, 1});
  const RigidTransform optical({0, 0, 1, -1, 0, 0, 0, -1, 0}, {});
  c.sensor2ego = RigidTransform::from_yaw(yaw, {1.0, 0, 1.6}) * optical;
  c.width = width;
  c.height = height;
  return c;
}

/// Writes the dataset and returns its manifest (as saved).
inline Manifest write_fixture_dataset(const std::filesystem::path& root, LabelFormat format, int frames_per_scene = 6) {
  namespace fs = std::filesystem;
  Manifest m;
  m.dataset = format == LabelFormat::Occ3dWaymo ? "fixture-waymo" : "fixture-nuscenes";
  m.label_format = format;
  m.grid.point_cloud_range = {-8, -8, -1, 8, 8, 2.2};
  m.grid.voxel_size = {0.8, 0.8, 0.8};
  m.classes = format == LabelFormat::Occ3dWaymo ? occ3d_waymo_classes() : occ3d_nuscenes_classes();
  m.free_label = static_cast<int64_t>(m.classes.size()) - 1;
  m.cameras = {"FRONT", "SIDE_LEFT"};
  const Camera cams[2] = {fixture_camera(0, 96, 64), fixture_camera(M_PI / 2, 96, 48)};
  const char* splits[] = {"train", "train", "val"};
  int64_t t = 1000000;
  for (int s = 0; s < 3; ++s) {
    Scene scene;
    scene.name = "scene" + std::to_string(s);
    scene.split = splits[s];
    for (int f = 0; f < frames_per_scene; ++f) {
      Frame fr;
      fr.index = f;
      fr.timestamp_us = (t += 100000);
      fr.ego2global = RigidTransform::from_yaw(0.01 * f, {100.0 * s + 1.5 * f, 0.2 * f, 0});
      for (int c = 0; c < 2; ++c) {
        CameraFrame cf;
        const std::string rel = "images/" + scene.name + "/" + std::to_string(f) + "_" + std::to_string(c) + ".png";
        fs::create_directories((root / rel).parent_path());
        cv::Mat img(static_cast<int>(cams[c].height), static_cast<int>(cams[c].width), CV_8UC3);
        for (int y = 0; y < img.rows; ++y)
          for (int x = 0; x < img.cols; ++x)
            img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>((x * 3 + f) % 256), static_cast<uchar>((y * 5 + s) % 256),
                                                static_cast<uchar>((x + y + c * 50) % 256));
        std::ofstream(root / rel, std::ios::binary) << encode_png(img);
        cf.image = rel;
        cf.intrinsics = cams[c].intrinsics;
        cf.sensor2ego = cams[c].sensor2ego;
        cf.width = cams[c].width;
        cf.height = cams[c].height;
        fr.cameras.push_back(cf);
      }
      // Labels: road on the lowest layer, a vehicle block, free elsewhere; masks cover x >= 0.
      auto sem = torch::full({20, 20, 4}, m.free_label, torch::kUInt8);
      const int64_t road = format == LabelFormat::Occ3dWaymo ? 13 : 11;
      const int64_t car = format == LabelFormat::Occ3dWaymo ? 1 : 4;
      sem.select(2, 0).fill_(road);
      sem.narrow(0, 12, 3).narrow(1, 8, 2).narrow(2, 1, 2).fill_(car);
      auto camera = torch::zeros({20, 20, 4}, torch::kBool);
      camera.narrow(0, 10, 10).fill_(true);
      auto lidar = torch::ones({20, 20, 4}, torch::kBool);
      lidar.narrow(1, 0, 2).fill_(false);
      auto infov = torch::ones({20, 20, 4}, torch::kBool);
      infov.narrow(0, 0, 5).fill_(false);
      std::string label;
      if (format == LabelFormat::Occ3dWaymo) {
        label = "voxel04/" + scene.name + "/" + std::to_string(f) + "_04.npz";
        fs::create_directories((root / label).parent_path());
        write_occ3d_waymo_labels(root / label, sem, m.free_label, infov, camera, lidar);
      } else {
        label = "gts/" + scene.name + "/" + std::to_string(f) + "/labels.npz";
        fs::create_directories((root / label).parent_path());
        save_npz(root / label, {{"semantics", sem}, {"mask_lidar", lidar.to(torch::kUInt8)},
                                {"mask_camera", camera.to(torch::kUInt8)}});
      }
      fr.label = label;
      scene.frames.push_back(fr);
    }
    m.scenes.push_back(scene);
  }
  save_manifest(m, root);
  return load_manifest(root);
}

}  // namespace cvtocc::test
