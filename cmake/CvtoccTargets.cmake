# cvtocc_add_layer(NAME SOURCES ... DEPENDS ...)
#   Declares the library target cvtocc_<NAME> for one layer of src/cvtocc/. Every layer links LibTorch and
#   shares one precompiled header for the LibTorch headers, so the expensive parse happens once per build.
set(CVTOCC_SRC_ROOT "${CMAKE_SOURCE_DIR}/src")

if(CVTOCC_USE_PCH)
  # The PCH owner: an object library with one trivial source, compiled with the same flags as every layer.
  file(WRITE "${CMAKE_BINARY_DIR}/pch_owner.cpp" "// owner of the shared LibTorch precompiled header\n")
  add_library(cvtocc_pch OBJECT "${CMAKE_BINARY_DIR}/pch_owner.cpp")
  target_link_libraries(cvtocc_pch PUBLIC ${CVTOCC_TORCH_LIBRARIES} cvtocc_warnings)
  target_include_directories(cvtocc_pch PUBLIC "${CVTOCC_SRC_ROOT}")
  target_precompile_headers(cvtocc_pch PRIVATE <torch/torch.h> <string> <vector> <memory>)
endif()

function(cvtocc_use_pch target)
  if(CVTOCC_USE_PCH)
    target_precompile_headers(${target} REUSE_FROM cvtocc_pch)
  endif()
endfunction()

function(cvtocc_add_layer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPENDS;PRIVATE_DEPENDS" ${ARGN})
  add_library(cvtocc_${name} STATIC ${ARG_SOURCES})
  add_library(cvtocc::${name} ALIAS cvtocc_${name})
  target_include_directories(cvtocc_${name} PUBLIC "${CVTOCC_SRC_ROOT}")
  target_link_libraries(cvtocc_${name} PUBLIC ${ARG_DEPENDS} ${CVTOCC_TORCH_LIBRARIES}
                                        PRIVATE ${ARG_PRIVATE_DEPENDS} cvtocc_warnings)
  cvtocc_use_pch(cvtocc_${name})
endfunction()
