# Sanitizer and fuzzing builds (make test-asan, make fuzz). Both apply to every target of the build folder, so
# they go in a folder of their own (build-asan), never the everyday build.
#   -DCVTOCC_SANITIZE=address,undefined   AddressSanitizer (with LeakSanitizer) and UndefinedBehaviorSanitizer;
#                                         any report aborts the test (-fno-sanitize-recover)
#   -DCVTOCC_BUILD_FUZZ=ON                the libFuzzer targets of fuzz/ (clang): coverage instrumentation on
#                                         every target, the fuzzer's main only in the fuzz targets
# LibTorch, OpenCV and the other libraries are not instrumented: their own memory errors go unseen, but every
# access of ours to their memory is checked.
set(CVTOCC_SANITIZE "" CACHE STRING "sanitizers for every target (-fsanitize=...), e.g. address,undefined")
option(CVTOCC_BUILD_FUZZ "Build the libFuzzer targets in fuzz/ (clang)" OFF)

if(CVTOCC_SANITIZE)
  add_compile_options(-fsanitize=${CVTOCC_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${CVTOCC_SANITIZE})
  message(STATUS "cvtocc: sanitizers ${CVTOCC_SANITIZE}")
endif()
if(CVTOCC_BUILD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "CVTOCC_BUILD_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
  message(STATUS "cvtocc: libFuzzer targets in fuzz/")
endif()
