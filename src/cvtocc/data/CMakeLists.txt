find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)

cvtocc_add_layer(data
  SOURCES
    zip_archive.cpp
    npy.cpp
    safetensors.cpp
    manifest.cpp
    occ_labels.cpp
    image_pipeline.cpp
    png_reader.cpp
    temporal_sampler.cpp
    sample_loader.cpp
    dataset_stats.cpp
  DEPENDS cvtocc::geometry ${OpenCV_LIBS}
  PRIVATE_DEPENDS ZLIB::ZLIB PNG::PNG nlohmann_json::nlohmann_json)
target_include_directories(cvtocc_data SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
