// Procedural driving scenes: a main street (straight and curved stretches) with an optional crossing street,
// sidewalks, buildings, trees, bushes, poles with signs and traffic lights, cones, parked and moving vehicles,
// pedestrians, cyclists, parked bicycles and motorcycles and generic objects; and the ego's drive along the
// main street at a planned speed profile.
#pragma once

#include <cstdint>
#include <vector>

#include "cvtocc/synth/world.h"

namespace cvtocc::synth {

/// How the ego drives through a scene (the paper's speed split is 1.0 m per frame at 10 Hz).
enum class SpeedProfile {
  StopAndGo,  ///< slows to a stop and pulls away (mostly < 3 m/s)
  Urban,      ///< 5 - 9 m/s
  Fast,       ///< 12 - 16 m/s
};

struct SceneSpec {
  uint64_t seed = 0;
  int frames = 40;
  double fps = 10.0;
  SpeedProfile profile = SpeedProfile::Urban;
  double parked_probability = 0.5;  ///< chance of a parked vehicle at each curb slot (6 - 16 m apart)
};

struct GeneratedScene {
  World world;
  std::vector<RigidTransform> ego2world;  ///< one per frame
  std::vector<double> speeds;             ///< planned ego speed (m/s) between frame k and k+1
};

GeneratedScene generate_scene(const SceneSpec& spec);

/// The profile of scene number n in a dataset: a fixed rotation so both speed halves are populated.
SpeedProfile profile_for_scene(int n);

}  // namespace cvtocc::synth
