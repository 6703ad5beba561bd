cvtocc_add_layer(losses
  SOURCES occupancy_losses.cpp
  DEPENDS cvtocc::core)
