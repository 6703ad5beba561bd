# libFuzzer targets for the readers of untrusted files (clang only; the sanitizer build, `make fuzz`).
# Each target's ctest entry (label fuzz) fuzzes for CVTOCC_FUZZ_SECONDS from the committed seed corpus
# (fuzz/corpus/<target>: files the project writes, fuzz/make_seed_corpus.sh) and grows a working corpus in the
# build folder. Inputs that once failed live in fuzz/regressions/<target> and run once each (label
# fuzz-regression), so a fixed bug stays fixed.
set(CVTOCC_FUZZ_SECONDS 60 CACHE STRING "seconds each fuzz target runs under ctest -L fuzz")

function(cvtocc_add_fuzzer name)
  cmake_parse_arguments(ARG "" "" "DEPENDS" ${ARGN})
  add_executable(${name} ${name}.cpp fuzz_main.cpp)
  target_link_libraries(${name} PRIVATE ${ARG_DEPENDS} cvtocc_warnings)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(${name} PRIVATE CVTOCC_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  cvtocc_use_pch(${name})
  set(work "${CMAKE_CURRENT_BINARY_DIR}/corpus/${name}")
  file(MAKE_DIRECTORY "${work}")
  # -rss_limit_mb / -malloc_limit_mb: an input that makes a reader allocate more than the file could hold is a
  # finding. -timeout: a hang is one. Findings are written to the build folder as crash-*/timeout-*/leak-*.
  set(seeds "${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}")
  if(NOT IS_DIRECTORY "${seeds}")
    message(FATAL_ERROR "fuzz: no seed corpus ${seeds} (fuzz/make_seed_corpus.sh writes it)")
  endif()
  add_test(NAME fuzz.${name}
           COMMAND ${name} -max_total_time=${CVTOCC_FUZZ_SECONDS} -timeout=10 -rss_limit_mb=3072
                   -malloc_limit_mb=1024 -print_final_stats=1 -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/${name}-
                   "${work}" "${seeds}")
  set_tests_properties(fuzz.${name} PROPERTIES LABELS fuzz TIMEOUT 600)
  file(GLOB regressions "${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name}/*")
  if(regressions)
    add_test(NAME fuzz-regression.${name} COMMAND ${name} ${regressions})
    set_tests_properties(fuzz-regression.${name} PROPERTIES LABELS fuzz-regression)
  endif()
endfunction()

cvtocc_add_fuzzer(npz_fuzzer DEPENDS cvtocc::data)
cvtocc_add_fuzzer(npy_fuzzer DEPENDS cvtocc::data)
cvtocc_add_fuzzer(safetensors_fuzzer DEPENDS cvtocc::data)
cvtocc_add_fuzzer(manifest_fuzzer DEPENDS cvtocc::data)
cvtocc_add_fuzzer(config_fuzzer DEPENDS cvtocc::config)
cvtocc_add_fuzzer(prediction_fuzzer DEPENDS cvtocc::infer)

add_executable(write_seeds write_seeds.cpp)
target_link_libraries(write_seeds PRIVATE cvtocc::data cvtocc_warnings)
cvtocc_use_pch(write_seeds)
