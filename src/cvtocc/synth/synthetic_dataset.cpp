#include "cvtocc/synth/synthetic_dataset.h"

#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>

#include <ATen/Parallel.h>
#include <opencv2/imgproc.hpp>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/data/manifest.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/data/png_writer.h"
#include "cvtocc/synth/renderer.h"
#include "cvtocc/synth/scene_generator.h"

namespace cvtocc::synth {

namespace fs = std::filesystem;

SynthPreset synth_preset(const std::string& name) {
  SynthPreset p;
  p.name = name;
  if (name == "tiny") {
    p.image_width = 160;
    p.image_height = 96;
    p.render_factor = 1;
    p.grid.voxel_size = {1.6, 1.6, 0.8};
    // 24 train and 8 val scenes of 4 s (docs/results.md §1): with the 4 train scenes of the first demos the model
    // learnt its training scenes and over-predicted occupied space on unseen ones, and 2 val scenes were too few
    // to measure it (the scores moved by 3 points of Non-Free IoU between two pairs of val scenes).
    p.scenes = 32;
    p.val_scenes = 8;
    p.frames = 40;
    p.camera_stride = 2;
    p.lidar.beams = 32;
    p.lidar.azimuths = 512;
  } else if (name == "experiment") {
    // The tiny rig and grid (the compute budget of docs/results.md), longer scenes: 24 train and 8 val
    // scenes (the profile cycle puts 4 fast and 4 slow ones in val) of 8 s each, so that the paper's 3 s history
    // span fits with room to spare, and denser parked rows for occlusion and parallax.
    p = synth_preset("tiny");
    p.name = name;
    p.scenes = 32;
    p.frames = 80;
    p.val_scenes = 8;
    p.parked_probability = 0.8;
  } else if (name == "parallax") {
    // The world of docs/results.md §4, where depth must come from motion: the experiment world's rig, grid,
    // scenes, streets and drives, with floating objects only (scene_generator.h: FloatingObjects) and no haze.
    p = synth_preset("experiment");
    p.name = name;
    p.floating_world = true;
    p.haze = 0.0;
  } else if (name == "waymo") {
    p.image_width = 1920;
    p.image_height = 1280;
    p.render_factor = 2;
    p.scenes = 4;
    p.frames = 40;
    p.camera_stride = 4;
  } else if (name == "nuscenes") {
    p.rig = RigKind::Nuscenes6;
    p.image_width = 1600;
    p.image_height = 900;
    p.render_factor = 2;
    p.scenes = 4;
    p.frames = 40;
    p.camera_stride = 4;
  } else {
    throw usage_error("--preset: expected tiny, experiment, parallax, waymo or nuscenes, got '", name, "'");
  }
  return p;
}

namespace {

cv::Mat preview_image(const std::vector<cv::Mat>& images, const SnapshotLabels& labels) {
  // Top: the cameras at a common height. Bottom: BEV of the top-most occupied class (x forward = up), the
  // same masked by camera visibility (unobserved voxels grey), and the infov / lidar coverage.
  const int h = 120;
  std::vector<cv::Mat> row;
  for (const auto& im : images) {
    cv::Mat r;
    cv::resize(im, r, cv::Size(std::max(1, im.cols * h / im.rows), h), 0, 0, cv::INTER_AREA);
    row.push_back(r);
  }
  cv::Mat top;
  cv::hconcat(row, top);
  const auto sem = labels.semantics.contiguous();
  const int64_t X = sem.size(0), Y = sem.size(1), Z = sem.size(2);
  const uint8_t* s = sem.data_ptr<uint8_t>();
  const auto cam = labels.camera.to(torch::kUInt8).contiguous();
  const auto fov = labels.infov.to(torch::kUInt8).contiguous();
  const auto lid = labels.lidar.to(torch::kUInt8).contiguous();
  const uint8_t *c = cam.data_ptr<uint8_t>(), *f = fov.data_ptr<uint8_t>(), *l = lid.data_ptr<uint8_t>();
  cv::Mat bev(static_cast<int>(X), static_cast<int>(Y), CV_8UC3), seen(bev.size(), CV_8UC3), masks(bev.size(), CV_8UC3);
  const auto& colors = waymo_class_colors_bgr();
  for (int64_t i = 0; i < X; ++i) {
    for (int64_t j = 0; j < Y; ++j) {
      int top_cls = kFree, top_seen = -1, nc = 0, nf = 0, nl = 0;
      for (int64_t k = Z - 1; k >= 0; --k) {
        const int64_t n = (i * Y + j) * Z + k;
        if (top_cls == kFree && s[n] != kFree) top_cls = s[n];
        if (top_seen < 0 && c[n] && s[n] != kFree) top_seen = s[n];
        nc += c[n];
        nf += f[n];
        nl += l[n];
      }
      // Image row = X - 1 - i (forward up), column = Y - 1 - j (left on the left).
      const int r = static_cast<int>(X - 1 - i), q = static_cast<int>(Y - 1 - j);
      const auto& col = colors[static_cast<size_t>(top_cls)];
      bev.at<cv::Vec3b>(r, q) = cv::Vec3b(col[0], col[1], col[2]);
      if (top_seen >= 0) {
        const auto& sc = colors[static_cast<size_t>(top_seen)];
        seen.at<cv::Vec3b>(r, q) = cv::Vec3b(sc[0], sc[1], sc[2]);
      } else {
        seen.at<cv::Vec3b>(r, q) = nc ? cv::Vec3b(255, 255, 255) : cv::Vec3b(96, 48, 0);  // seen free / unobserved
      }
      masks.at<cv::Vec3b>(r, q) = cv::Vec3b(static_cast<uchar>(255 * nl / Z), static_cast<uchar>(255 * nc / Z),
                                            static_cast<uchar>(255 * nf / Z));
    }
  }
  std::vector<cv::Mat> maps;
  for (auto* m : {&bev, &seen, &masks}) {
    cv::Mat r;
    cv::resize(*m, r, cv::Size(240, 240), 0, 0, cv::INTER_NEAREST);
    maps.push_back(r);
  }
  cv::Mat bottom;
  cv::hconcat(maps, bottom);
  const int w = std::max(top.cols, bottom.cols);
  cv::Mat canvas(top.rows + bottom.rows, w, CV_8UC3, cv::Scalar(30, 30, 30));
  top.copyTo(canvas(cv::Rect(0, 0, top.cols, top.rows)));
  bottom.copyTo(canvas(cv::Rect(0, top.rows, bottom.cols, bottom.rows)));
  return canvas;
}

// zlib level 1: the bytes cv::imwrite(path, img, {IMWRITE_PNG_COMPRESSION, 1}) wrote before issue 38. Written in
// place: the whole dataset is staged in a temporary folder and moved into place when it is complete.
void write_png(const fs::path& path, const cv::Mat& img) {
  const std::string bytes = encode_png(img, PngEncoding{1});
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.flush();
  if (!out) throw input_error(path.string(), ": cannot write image: ", std::strerror(errno));
}

}  // namespace

SynthStats generate_synthetic_dataset(const SynthOptions& opts, const std::function<void(int64_t, int64_t)>& progress) {
  CVTOCC_CHECK(opts.scenes >= 1, "--scenes: expected at least 1, got ", opts.scenes);
  CVTOCC_CHECK(opts.frames >= 1, "--frames: expected at least 1, got ", opts.frames);
  const SynthPreset& p = opts.preset;
  std::error_code ec;
  fs::path out = opts.out;  // "data/" names the folder "data": its partial sibling goes beside it, not inside
  while (!out.has_filename() && out.has_relative_path()) out = out.parent_path();
  if (fs::exists(out) && !fs::is_empty(out, ec) && !opts.overwrite) {
    throw input_error(out.string(), ": exists and is not empty (pass --force to replace it)");
  }
  const fs::path parent = out.has_parent_path() ? out.parent_path() : fs::path(".");
  fs::create_directories(parent);
  // The partial folders of killed runs are removed; a live run's (another process writing the same folder) is kept.
  remove_stale_temporaries(parent, "." + out.filename().string() + ".partial-");
  const fs::path tmp = parent / ("." + out.filename().string() + ".partial-" + writer_tag());
  fs::remove_all(tmp, ec);
  SynthStats stats;
  try {
    fs::create_directories(tmp);
    const VoxelGrid grid(p.grid);
    const std::vector<Camera> rig = make_rig(p.rig, p.image_width, p.image_height);
    Manifest m;
    m.dataset = "synthetic-" + p.name;
    m.label_format = LabelFormat::Occ3dWaymo;
    m.grid = p.grid;
    m.classes = occ3d_waymo_classes();
    m.free_label = kFree;
    for (const auto& c : rig) m.cameras.push_back(c.name);
    CVTOCC_CHECK(opts.val_scenes >= 0 && (opts.val_scenes == 0 || opts.val_scenes < opts.scenes),
                 "--val-scenes: expected 0 (a third) up to scenes - 1 = ", opts.scenes - 1, ", got ", opts.val_scenes);
    const int val = opts.val_scenes > 0 ? opts.val_scenes : opts.scenes >= 2 ? std::max(1, opts.scenes / 3) : 0;
    const int64_t total = static_cast<int64_t>(opts.scenes) * opts.frames;
    int64_t done = 0;
    for (int n = 0; n < opts.scenes; ++n) {
      SceneSpec spec;
      spec.seed = opts.seed * 1000003ULL + static_cast<uint64_t>(n);
      spec.frames = opts.frames;
      spec.profile = profile_for_scene(n);
      spec.parked_probability = p.parked_probability;
      spec.floating_world = p.floating_world;
      if (p.floating_world) spec.floating.high = p.grid.point_cloud_range[5];  // the top of the labelled band
      const auto w0 = std::chrono::steady_clock::now();
      const GeneratedScene scene = generate_scene(spec);
      stats.world_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
      Scene ms;
      char name[16];
      std::snprintf(name, sizeof name, "%03d", n);
      ms.name = name;
      ms.split = n >= opts.scenes - val ? "val" : "train";
      fs::create_directories(tmp / "images" / ms.name);
      fs::create_directories(tmp / "labels" / ms.name);
      if (opts.preview) fs::create_directories(tmp / "preview");
      for (int k = 0; k < opts.frames; ++k) {
        const auto t0 = std::chrono::steady_clock::now();
        const double t = k / 10.0;
        const auto prims = scene.world.primitives_at(t);
        const SceneIndex index(prims);
        const RigidTransform& ego2world = scene.ego2world[static_cast<size_t>(k)];
        char fname[32];
        std::snprintf(fname, sizeof fname, "%03d", k);
        Frame fr;
        fr.index = k;
        fr.timestamp_us = static_cast<int64_t>(k) * 100000;
        fr.ego2global = ego2world;
        std::vector<cv::Mat> images;
        std::vector<Camera> render_rig;
        for (const Camera& cam : rig) {
          Camera rc = cam.resized(1.0 / p.render_factor);
          render_rig.push_back(rc);
          RenderView view;
          view.intrinsics = rc.intrinsics;
          view.sensor2world = ego2world * cam.sensor2ego;
          view.width = static_cast<int>(rc.width);
          view.height = static_cast<int>(rc.height);
          view.haze = p.haze;
          cv::Mat img = render(scene.world, index, view).bgr;
          if (p.render_factor != 1) {
            cv::Mat up;
            cv::resize(img, up, cv::Size(static_cast<int>(cam.width), static_cast<int>(cam.height)), 0, 0, cv::INTER_LINEAR);
            img = up;
          }
          const std::string rel = "images/" + ms.name + "/" + fname + "_" + cam.name + ".png";
          images.push_back(img);
          CameraFrame cf;
          cf.image = rel;
          cf.intrinsics = cam.intrinsics;
          cf.sensor2ego = cam.sensor2ego;
          cf.width = cam.width;
          cf.height = cam.height;
          fr.cameras.push_back(cf);
        }
        // PNG encoding is single-threaded in OpenCV: encode the cameras side by side.
        at::parallel_for(0, static_cast<int64_t>(rig.size()), 1, [&](int64_t a, int64_t b) {
          for (int64_t c = a; c < b; ++c) write_png(tmp / fr.cameras[static_cast<size_t>(c)].image, images[static_cast<size_t>(c)]);
        });
        const SnapshotLabels labels =
            label_snapshot(prims, scene.world.ground, ego2world, grid, render_rig, p.camera_stride, p.lidar);
        fr.label = "labels/" + ms.name + "/" + fname + "_04.npz";
        write_occ3d_waymo_labels(tmp / fr.label, labels.semantics, kFree, labels.infov, labels.camera, labels.lidar);
        if (opts.preview) write_png(tmp / "preview" / (ms.name + "_" + fname + ".png"), preview_image(images, labels));
        ms.frames.push_back(std::move(fr));
        stats.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        ++stats.frames;
        if (progress) progress(++done, total);
      }
      m.scenes.push_back(std::move(ms));
    }
    save_manifest(m, tmp);
    if (fs::exists(out)) fs::remove_all(out);
    fs::rename(tmp, out);
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  return stats;
}

}  // namespace cvtocc::synth
