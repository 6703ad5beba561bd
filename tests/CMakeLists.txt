# Test suites mirror src/. Labels: unit (fast, every run), op (custom ops against their references),
# smoke (end-to-end on tiny data), slow (paper-scale; not in the everyday run).
find_package(GTest REQUIRED)
find_package(JPEG REQUIRED)  # the image codecs' tests write JPEGs with libjpeg
include(GoogleTest)

# cvtocc_add_test_suite(NAME SOURCES ... DEPENDS ... LABELS ...)
# ENVIRONMENT: VAR=value pairs set for every test of the suite.
function(cvtocc_add_test_suite name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPENDS;LABELS;ENVIRONMENT" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPENDS} GTest::gtest GTest::gtest_main cvtocc_warnings)
  target_compile_definitions(${name} PRIVATE CVTOCC_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                             CVTOCC_TEST_TMP="${CMAKE_BINARY_DIR}/test-tmp")
  cvtocc_use_pch(${name})
  if(ARG_ENVIRONMENT)
    gtest_discover_tests(${name} PROPERTIES LABELS "${ARG_LABELS}" ENVIRONMENT "${ARG_ENVIRONMENT}" DISCOVERY_TIMEOUT 60)
  else()
    gtest_discover_tests(${name} PROPERTIES LABELS "${ARG_LABELS}" DISCOVERY_TIMEOUT 60)
  endif()
endfunction()

cvtocc_add_test_suite(core_tests
  SOURCES core/error_test.cpp core/config_test.cpp core/progress_test.cpp core/atomic_file_test.cpp
          core/runtime_test.cpp core/random_test.cpp core/large_tensor_test.cpp core/subprocess_test.cpp
          core/op_profile_test.cpp core/device_test.cpp core/stop_request_test.cpp core/folder_lock_test.cpp
  DEPENDS cvtocc::core LABELS unit)

cvtocc_add_test_suite(geometry_tests
  SOURCES geometry/mat4_test.cpp geometry/rigid_transform_test.cpp geometry/voxel_grid_test.cpp
          geometry/camera_test.cpp geometry/line_of_sight_test.cpp
  DEPENDS cvtocc::geometry LABELS unit)

cvtocc_add_test_suite(data_tests
  SOURCES data/npy_test.cpp data/safetensors_test.cpp data/manifest_test.cpp data/occ_labels_test.cpp
          data/image_pipeline_test.cpp data/image_codecs_test.cpp data/temporal_sampler_test.cpp
          data/sample_loader_test.cpp
  DEPENDS cvtocc::data nlohmann_json::nlohmann_json JPEG::JPEG LABELS unit)
# OpenCV's imgcodecs is the reference of the image codecs' tests (the library never links it): where it is
# installed, they compare against it; elsewhere those comparisons are left out and the rest run.
find_package(OpenCV QUIET COMPONENTS imgcodecs)
if(OpenCV_FOUND)
  target_link_libraries(data_tests PRIVATE ${OpenCV_LIBS})
  set_source_files_properties(data/image_codecs_test.cpp PROPERTIES COMPILE_DEFINITIONS CVTOCC_TEST_HAVE_IMGCODECS=1)
else()
  message(STATUS "cvtocc: no OpenCV imgcodecs: the image codecs' tests run without their OpenCV reference")
endif()

cvtocc_add_test_suite(config_tests
  SOURCES config/experiment_config_test.cpp
  DEPENDS cvtocc::config LABELS unit)

cvtocc_add_test_suite(eval_tests
  SOURCES eval/eval_test.cpp eval/ray_iou_test.cpp
  DEPENDS cvtocc::eval LABELS unit)

# The sanitizer build (make test-asan, CVTOCC_SANITIZE) runs the suites above: the layers without LibTorch
# kernels in their hot path (core, geometry, data, config, eval). The network's suites and everything that runs
# the cvtocc binary stay in the everyday build.
if(CVTOCC_SANITIZE)
  return()
endif()

cvtocc_add_test_suite(synth_tests
  SOURCES synth/synth_test.cpp
  DEPENDS cvtocc::synth LABELS unit)

cvtocc_add_test_suite(ops_tests
  SOURCES ops/ms_deform_attn_test.cpp ops/modulated_deform_conv_test.cpp ops/cost_volume_sampling_test.cpp
          ops/cost_volume_conv_test.cpp ops/voxel_pooling_test.cpp ops/stereo_correlation_test.cpp
          ops/conv3d_depth_slices_test.cpp ops/op_dispatch_test.cpp ops/op_device_test.cpp
  DEPENDS cvtocc::ops LABELS op
  # OpOnDevice.*: the ops on a device of their own, LibTorch's lazy-tensor device (TorchScript backend, which
  # computes on the CPU but refuses a CPU operand); scripts/gpu-check.sh runs them with CVTOCC_TEST_DEVICE=cuda.
  ENVIRONMENT CVTOCC_TEST_DEVICE=lazy)

# Paper-scale agreement of the ops (label slow: `make test-all`, not the everyday run).
cvtocc_add_test_suite(ops_paper_scale_tests
  SOURCES ops/cost_volume_paper_scale_test.cpp
  DEPENDS cvtocc::ops LABELS slow)

cvtocc_add_test_suite(models_tests
  SOURCES models/temporal_net_test.cpp models/cost_volume_test.cpp models/warp_concat_test.cpp
          models/occupancy_network_test.cpp models/tiny_training_test.cpp models/bev_history_test.cpp
          models/solofusion_parts_test.cpp models/solofusion_network_test.cpp
  DEPENDS cvtocc::models cvtocc::losses cvtocc::synth LABELS unit)

cvtocc_add_test_suite(losses_tests
  SOURCES losses/occupancy_losses_test.cpp
  DEPENDS cvtocc::losses LABELS unit)

cvtocc_add_test_suite(distributed_tests
  SOURCES distributed/distributed_test.cpp
  DEPENDS cvtocc::distributed LABELS unit)

cvtocc_add_test_suite(train_tests
  SOURCES train/train_test.cpp train/training_step_test.cpp
  DEPENDS cvtocc::train cvtocc::synth LABELS unit)

cvtocc_add_test_suite(parity_tests
  SOURCES parity/stage_runner_test.cpp
  DEPENDS cvtocc::parity cvtocc::synth LABELS unit)

cvtocc_add_test_suite(cli_tests
  SOURCES apps/cli_test.cpp
  DEPENDS cvtocc::core LABELS unit)
target_compile_definitions(cli_tests PRIVATE CVTOCC_BINARY="$<TARGET_FILE:cvtocc>")
add_dependencies(cli_tests cvtocc)

# The Python converters in tools/ (stdlib + numpy: Debian's python3, not a virtualenv's).
find_program(CVTOCC_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT CVTOCC_PYTHON)
  find_program(CVTOCC_PYTHON NAMES python3 REQUIRED)
endif()
add_test(NAME tools.converters
         COMMAND "${CVTOCC_PYTHON}" "${CMAKE_CURRENT_SOURCE_DIR}/tools/test_converters.py" --cvtocc $<TARGET_FILE:cvtocc>)
set_tests_properties(tools.converters PROPERTIES LABELS unit)
# tools/pth_to_safetensors.py needs torch (Debian's python3-torch, installed by scripts/install-deps.sh).
add_test(NAME tools.pth_to_safetensors
         COMMAND "${CVTOCC_PYTHON}" "${CMAKE_CURRENT_SOURCE_DIR}/tools/test_pth_to_safetensors.py" --cvtocc $<TARGET_FILE:cvtocc>)
set_tests_properties(tools.pth_to_safetensors PROPERTIES LABELS unit)
# The ops as a PyTorch extension (python/cvtocc_ops, issue 38): built against Debian's python3-torch and tested from
# Python (each op against a pure-PyTorch reference, gradcheck in double, the refusals); skipped without torch.
add_test(NAME python.ops COMMAND "${CMAKE_SOURCE_DIR}/python/build_and_test.sh")
set_tests_properties(python.ops PROPERTIES LABELS unit SKIP_RETURN_CODE 77 ENVIRONMENT "PYTHON=${CVTOCC_PYTHON}")

cvtocc_add_test_suite(infer_tests
  SOURCES infer/predictor_test.cpp
  DEPENDS cvtocc::infer cvtocc::synth LABELS unit)

# The end-to-end pipeline through the binary: train, kill + resume, eval, infer, render, bad inputs.
add_test(NAME smoke.pipeline
         COMMAND "${CVTOCC_PYTHON}" "${CMAKE_CURRENT_SOURCE_DIR}/smoke/test_pipeline.py" --cvtocc $<TARGET_FILE:cvtocc>)
set_tests_properties(smoke.pipeline PROPERTIES LABELS smoke TIMEOUT 1200)
# Data-parallel training: two ranks on c10d Gloo over loopback (needs the Gloo build; see src/cvtocc/distributed).
if(CVTOCC_WITH_GLOO)
  add_test(NAME smoke.distributed
           COMMAND "${CVTOCC_PYTHON}" "${CMAKE_CURRENT_SOURCE_DIR}/smoke/test_distributed.py" --cvtocc $<TARGET_FILE:cvtocc>)
  set_tests_properties(smoke.distributed PROPERTIES LABELS smoke TIMEOUT 900)
endif()

cvtocc_add_test_suite(experiments_tests
  SOURCES experiments/experiments_test.cpp
  DEPENDS cvtocc::experiments LABELS unit)
# The runner trains and evaluates through the binary: the everyday suite's smoke label.
cvtocc_add_test_suite(experiments_runner_tests
  SOURCES experiments/runner_test.cpp
  DEPENDS cvtocc::experiments LABELS smoke)
target_compile_definitions(experiments_runner_tests PRIVATE CVTOCC_BINARY="$<TARGET_FILE:cvtocc>")
add_dependencies(experiments_runner_tests cvtocc)

# The viewer in a real browser (label browser): headless Chromium on the page `cvtocc view` writes. Registered
# when the install script has put Chromium, Node.js (20 or later) and the pinned npm packages (three.js,
# playwright-core, pngjs) on the machine.
find_program(CVTOCC_NODE node)
if(CVTOCC_NODE)  # playwright-core 1.66 needs Node.js 20 or later
  execute_process(COMMAND ${CVTOCC_NODE} --version OUTPUT_VARIABLE node_version OUTPUT_STRIP_TRAILING_WHITESPACE)
  string(REGEX MATCH "^v([0-9]+)" node_major "${node_version}")
  if(NOT CMAKE_MATCH_1 OR CMAKE_MATCH_1 LESS 20)
    message(STATUS "cvtocc: node ${node_version} is older than 20 (playwright-core)")
    unset(CVTOCC_NODE)
    set(CVTOCC_NODE "")
  endif()
endif()
find_program(CVTOCC_CHROMIUM NAMES chromium chromium-browser)
set(CVTOCC_WEB_MODULES "${CMAKE_SOURCE_DIR}/src/cvtocc/viz/web/node_modules")
if(CVTOCC_NODE AND CVTOCC_CHROMIUM AND EXISTS "${CVTOCC_WEB_MODULES}/three/build/three.min.js"
   AND EXISTS "${CVTOCC_WEB_MODULES}/playwright-core/package.json" AND EXISTS "${CVTOCC_WEB_MODULES}/pngjs/package.json")
  add_test(NAME viewer_browser
           COMMAND ${CVTOCC_NODE} "${CMAKE_SOURCE_DIR}/tests/viewer/viewer_browser_test.mjs" $<TARGET_FILE:cvtocc>
                   "${CMAKE_SOURCE_DIR}" "${CMAKE_BINARY_DIR}/test-tmp/viewer_browser")
  set_tests_properties(viewer_browser PROPERTIES LABELS browser TIMEOUT 300)
else()
  message(STATUS "cvtocc: the browser test is off (needs node, chromium and src/cvtocc/viz/web/node_modules: "
                 "scripts/install-deps.sh)")
endif()
