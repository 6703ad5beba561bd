# Evaluation (spec §5): confusion matrix, Occ3D mIoU, the paper's splits, reports, the class-prior baseline.
cvtocc_add_layer(eval
  SOURCES confusion_matrix.cpp occupancy_metrics.cpp occupancy_evaluator.cpp ray_iou.cpp class_prior.cpp evaluate.cpp
  DEPENDS cvtocc::infer cvtocc::distributed nlohmann_json::nlohmann_json)
