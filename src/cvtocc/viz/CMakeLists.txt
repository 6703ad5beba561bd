# Pictures: BEV class maps, voxel views, camera montages, training curves (OpenCV, PNG).
cvtocc_add_layer(viz
  SOURCES renders.cpp charts.cpp
  DEPENDS cvtocc::eval
  PRIVATE_DEPENDS nlohmann_json::nlohmann_json)
