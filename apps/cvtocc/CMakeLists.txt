add_executable(cvtocc
  main.cpp
  cli_common.cpp
  cmd_config.cpp
  cmd_inspect_data.cpp
  cmd_synth.cpp
  cmd_bench.cpp
  cmd_bench_network.cpp
  cmd_bench_train.cpp
  cmd_bench_rayiou.cpp
  cmd_inspect_model.cpp
  cmd_inspect_history.cpp
  cmd_run_module.cpp
  cmd_train.cpp
  cmd_eval.cpp
  cmd_infer.cpp
  cmd_baseline.cpp
  cmd_render.cpp
  cmd_view.cpp
  cmd_experiment.cpp)
target_link_libraries(cvtocc PRIVATE cvtocc::experiments cvtocc::parity cvtocc::viz cvtocc::eval cvtocc::train cvtocc::config cvtocc::synth CLI11::CLI11 nlohmann_json::nlohmann_json cvtocc_warnings)
cvtocc_use_pch(cvtocc)
# The binary lands at the top of the build tree: build/cvtocc.
set_target_properties(cvtocc PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")
