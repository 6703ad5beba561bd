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

/// The parallax world's floating objects (docs/results.md §4): nothing stands on the ground, so that one frame
/// fixes the ray to a surface but not its distance. Each object is one primitive of a class drawn uniformly,
/// its shape, material and colour given by the class, its angular size at the ego's lane independent of its
/// distance (half extents = alpha x lateral distance, alpha log-uniform), its texture scaled with that distance
/// (a texture of the same angular frequency at every range), its bottom uniform over the heights that keep it
/// inside the labelled band, its yaw uniform.
struct FloatingObjects {
  double spacing_min = 1.5, spacing_max = 4.0;  ///< metres between objects along the street, per side
  double lateral_min = 5.0, lateral_max = 38.0;  ///< |offset| from the street's centreline (m)
  double alpha_min = 0.03, alpha_max = 0.10;     ///< half extent / lateral distance from the ego's lane
  double low = 1.5, high = 5.4;                  ///< the band the objects lie in (m above ground; the layer
                                                 ///< below 1.4 m stays free under them)
  double max_half_xy = 3.0, max_half_z = 2.0;    ///< size caps (m)
  double texture_per_metre = 0.1;                ///< texture scale per metre of lateral distance (10 m: 1)
};

struct SceneSpec {
  uint64_t seed = 0;
  int frames = 40;
  double fps = 10.0;
  SpeedProfile profile = SpeedProfile::Urban;
  double parked_probability = 0.5;  ///< chance of a parked vehicle at each curb slot (6 - 16 m apart)
  /// The parallax world: floating objects only (no buildings, street furniture, parked or moving traffic);
  /// the streets, the ground and the ego's drive as in every world.
  bool floating_world = false;
  FloatingObjects floating;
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
