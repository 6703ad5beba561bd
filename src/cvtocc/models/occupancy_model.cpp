#include "cvtocc/models/occupancy_model.h"

#include <stdexcept>

#include "cvtocc/core/error.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/models/solofusion_network.h"

namespace cvtocc {

OccupancyModel make_occupancy_model(const ModelConfig& cfg, const GridConfig& grid) {
  switch (cfg.type) {
    case ModelType::BevFormer:
      return std::make_shared<OccupancyNetworkImpl>(cfg, grid);
    case ModelType::SoloFusion:
      return std::make_shared<SoloFusionNetworkImpl>(cfg, grid);
  }
  throw std::logic_error("make_occupancy_model: unknown model type");
}

void require_model_type(const ModelConfig& cfg, ModelType type, const char* network) {
  if (cfg.type != type) {
    throw usage_error(network, " builds model.type ", enum_name(type, model_type_names()), ", not ",
                      enum_name(cfg.type, model_type_names()), " (make_occupancy_model builds the network of a config)");
  }
}

void validate_model_config(const ModelConfig& cfg, const GridConfig& grid) {
  if (cfg.type == ModelType::SoloFusion) {
    validate_solofusion_config(cfg, grid);
  } else {
    validate_bevformer_config(cfg, grid);
  }
}

}  // namespace cvtocc
