# The commit is read at build time (not only at configure time) so that `cvtocc --version` stays true.
set(CVTOCC_COMMIT_CPP "${CMAKE_CURRENT_BINARY_DIR}/build_commit.cpp")
add_custom_target(cvtocc_build_commit
  COMMAND "${CMAKE_COMMAND}" -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DOUT=${CVTOCC_COMMIT_CPP}
          -P "${CMAKE_SOURCE_DIR}/cmake/WriteBuildCommit.cmake"
  BYPRODUCTS "${CVTOCC_COMMIT_CPP}"
  COMMENT "cvtocc: recording the git commit")

cvtocc_add_layer(core
  SOURCES
    error.cpp
    log.cpp
    progress.cpp
    config.cpp
    config_yaml.cpp
    atomic_file.cpp
    large_tensor.cpp
    op_profile.cpp
    runtime.cpp
    device.cpp
    random.cpp
    subprocess.cpp
    stop_request.cpp
    folder_lock.cpp
    precision.cpp
    "${CVTOCC_COMMIT_CPP}"
  DEPENDS spdlog::spdlog Threads::Threads
  PRIVATE_DEPENDS yaml-cpp ${CMAKE_DL_LIBS})
add_dependencies(cvtocc_core cvtocc_build_commit)
configure_file(build_config.h.in "${CMAKE_CURRENT_BINARY_DIR}/generated/cvtocc/core/build_config.h" @ONLY)
target_include_directories(cvtocc_core PRIVATE "${CMAKE_CURRENT_BINARY_DIR}/generated")
# The generated file does not take part in the shared PCH.
set_source_files_properties("${CVTOCC_COMMIT_CPP}" PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
