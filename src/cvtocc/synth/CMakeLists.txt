cvtocc_add_layer(synth
  SOURCES
    world.cpp
    scene_index.cpp
    renderer.cpp
    occupancy_labels.cpp
    camera_rig.cpp
    scene_generator.cpp
    synthetic_dataset.cpp
  DEPENDS cvtocc::data)
