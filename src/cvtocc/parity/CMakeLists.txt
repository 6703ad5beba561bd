# The parity harness (cvtocc run-module): one stage of the network on named tensors.
cvtocc_add_layer(parity
  SOURCES stage_runner.cpp
  DEPENDS cvtocc::config)
