# Training (spec §4): AdamW groups, warmup + cosine, checkpoints, resume, the training loop.
cvtocc_add_layer(train
  SOURCES adamw.cpp lr_schedule.cpp checkpoint.cpp training_step.cpp trainer.cpp
  DEPENDS cvtocc::config cvtocc::distributed
  PRIVATE_DEPENDS nlohmann_json::nlohmann_json spdlog::spdlog)
