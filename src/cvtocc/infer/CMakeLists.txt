# Streaming inference: the predictor that owns the BEV history, the split streamer, and prediction files.
cvtocc_add_layer(infer
  SOURCES occupancy_predictor.cpp prediction_files.cpp stream_runner.cpp history_evidence.cpp
  DEPENDS cvtocc::config
  PRIVATE_DEPENDS nlohmann_json::nlohmann_json)
