cvtocc_add_layer(geometry
  SOURCES
    mat4.cpp
    rigid_transform.cpp
    voxel_grid.cpp
    camera.cpp
    line_of_sight.cpp
  DEPENDS cvtocc::core)
