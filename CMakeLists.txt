cmake_minimum_required(VERSION 3.18)
project(cvtocc VERSION 0.1.0 LANGUAGES CXX)

# ---------------------------------------------------------------------------------------------------------
# Options
option(CVTOCC_BUILD_TESTS "Build the GoogleTest suites (ctest labels: unit, op, smoke, slow)" ON)
option(CVTOCC_BUILD_BENCH "Build the Google Benchmark programs in bench/ (build/bench/ops_bench)" ON)
option(CVTOCC_USE_PCH "Precompile the LibTorch headers" ON)
option(CVTOCC_WERROR "Treat warnings in project code as errors" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(CvtoccCcache)
include(CvtoccWarnings)
include(CvtoccSanitizers)

# ---------------------------------------------------------------------------------------------------------
# Dependencies (Debian packages; scripts/install-deps.sh installs them). LibTorch comes from Debian's
# libtorch-dev (1.13, CPU) or from any LibTorch 2.x tree given through CMAKE_PREFIX_PATH.
find_package(Torch REQUIRED)
# ATen's at::parallel_for is a header template: with LibTorch's OpenMP backend (Debian's and the official
# builds) it runs on several threads only in code compiled with OpenMP. Without the flag every custom kernel
# here would silently run on one thread, so OpenMP is required and every target gets it with LibTorch.
find_package(OpenMP REQUIRED COMPONENTS CXX)
set(CVTOCC_TORCH_LIBRARIES ${TORCH_LIBRARIES} OpenMP::OpenMP_CXX)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

# TorchConfig appends its required flags (the C++ ABI switch) to CMAKE_CXX_FLAGS; they apply to every target.
message(STATUS "cvtocc: LibTorch ${Torch_VERSION} from ${Torch_DIR}")
if(TARGET torch_cuda OR TORCH_CUDA_LIBRARIES)
  set(CVTOCC_WITH_CUDA ON)
else()
  set(CVTOCC_WITH_CUDA OFF)
endif()
message(STATUS "cvtocc: CUDA build ${CVTOCC_WITH_CUDA}")

# ---------------------------------------------------------------------------------------------------------
# One library target per layer, linked in dependency order (a layer may include only those below it).
include(CvtoccTargets)
add_subdirectory(src/cvtocc)
add_subdirectory(apps/cvtocc)

if(CVTOCC_BUILD_TESTS OR CVTOCC_BUILD_FUZZ)
  enable_testing()
endif()
if(CVTOCC_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(CVTOCC_BUILD_FUZZ)
  add_subdirectory(fuzz)
endif()
if(CVTOCC_BUILD_BENCH AND NOT CVTOCC_SANITIZE)
  add_subdirectory(bench)
endif()
