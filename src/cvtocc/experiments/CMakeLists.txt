# The paper's experiments (docs/results.md): grid specs, the resumable runner (train and eval as child
# processes), run records, aggregation over seeds with the 2-sigma rule, result tables and charts, and the
# parallax budget. Above train/ and eval/, which it drives through the cvtocc binary.
cvtocc_add_layer(experiments
  SOURCES grid_spec.cpp run_record.cpp aggregate.cpp runner.cpp results_report.cpp parallax.cpp
  DEPENDS cvtocc::viz cvtocc::config cvtocc::synth nlohmann_json::nlohmann_json
  PRIVATE_DEPENDS yaml-cpp)
