# OpenCV: its core and imgproc only (the image type, resizing, padding). Not imgcodecs: Debian's pulls GDAL and some
# 200 packages, more than a GPU machine's kit can carry (issue 38); PNG goes through libpng and JPEG through libjpeg
# (png_reader, png_writer, jpeg_reader). Where OpenCV's CMake package is absent (a kit of core and imgproc without
# libopencv-dev, which requires every module), the two libraries are found by their files.
find_package(OpenCV QUIET COMPONENTS core imgproc)
if(OpenCV_FOUND)
  set(CVTOCC_OPENCV_LIBS ${OpenCV_LIBS})
  set(CVTOCC_OPENCV_INCLUDE_DIRS ${OpenCV_INCLUDE_DIRS})
else()
  find_path(CVTOCC_OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4)
  find_library(CVTOCC_OPENCV_CORE_LIBRARY opencv_core)
  find_library(CVTOCC_OPENCV_IMGPROC_LIBRARY opencv_imgproc)
  if(NOT CVTOCC_OPENCV_INCLUDE_DIR OR NOT CVTOCC_OPENCV_CORE_LIBRARY OR NOT CVTOCC_OPENCV_IMGPROC_LIBRARY)
    message(FATAL_ERROR "cvtocc: OpenCV's core and imgproc not found (Debian: libopencv-core-dev "
                        "libopencv-imgproc-dev, which scripts/install-deps.sh installs; or set CMAKE_PREFIX_PATH)")
  endif()
  set(CVTOCC_OPENCV_LIBS ${CVTOCC_OPENCV_IMGPROC_LIBRARY} ${CVTOCC_OPENCV_CORE_LIBRARY})
  set(CVTOCC_OPENCV_INCLUDE_DIRS ${CVTOCC_OPENCV_INCLUDE_DIR})
  message(STATUS "cvtocc: OpenCV core and imgproc by their files (no OpenCVConfig.cmake): ${CVTOCC_OPENCV_CORE_LIBRARY}")
endif()
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)

cvtocc_add_layer(data
  SOURCES
    zip_archive.cpp
    npy.cpp
    safetensors.cpp
    manifest.cpp
    occ_labels.cpp
    image_pipeline.cpp
    exif_orientation.cpp
    png_reader.cpp
    png_writer.cpp
    jpeg_reader.cpp
    temporal_sampler.cpp
    sample_loader.cpp
    dataset_stats.cpp
  DEPENDS cvtocc::geometry ${CVTOCC_OPENCV_LIBS}
  PRIVATE_DEPENDS ZLIB::ZLIB PNG::PNG JPEG::JPEG nlohmann_json::nlohmann_json)
target_include_directories(cvtocc_data SYSTEM PUBLIC ${CVTOCC_OPENCV_INCLUDE_DIRS})
