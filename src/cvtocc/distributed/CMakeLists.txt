# Data-parallel ranks on c10d (issue 16): the torchrun environment, the process group (Gloo on the CPU, NCCL on
# CUDA), parameter broadcast and bucketed gradient all-reduce, and the local launcher behind `--nproc`.
# c10d's Gloo needs gloo's headers (Debian: libgloo-dev); without them the layer builds for one process and a
# world of more than one rank is a clear error.
find_path(CVTOCC_GLOO_INCLUDE_DIR gloo/config.h HINTS ${TORCH_INCLUDE_DIRS})
set(_torch_defs "")
if(TARGET torch_cpu)
  get_target_property(_torch_defs torch_cpu INTERFACE_COMPILE_DEFINITIONS)
endif()
if(CVTOCC_GLOO_INCLUDE_DIR AND ("${_torch_defs}" MATCHES "USE_C10D_GLOO"))
  set(CVTOCC_WITH_GLOO ON)
else()
  set(CVTOCC_WITH_GLOO OFF)
endif()
message(STATUS "cvtocc: c10d Gloo (multi-process training) ${CVTOCC_WITH_GLOO}")
set(CVTOCC_WITH_GLOO ${CVTOCC_WITH_GLOO} CACHE INTERNAL "c10d Gloo found (multi-process training)")

cvtocc_add_layer(distributed
  SOURCES process_group.cpp data_parallel.cpp local_launcher.cpp
  DEPENDS cvtocc::core)
if(CVTOCC_WITH_GLOO)
  target_compile_definitions(cvtocc_distributed PRIVATE CVTOCC_WITH_GLOO)
  target_include_directories(cvtocc_distributed SYSTEM PRIVATE ${CVTOCC_GLOO_INCLUDE_DIR})
endif()
