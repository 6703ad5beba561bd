cvtocc_add_layer(config
  SOURCES experiment_config.cpp run_config.cpp
  DEPENDS cvtocc::data cvtocc::models cvtocc::losses)
