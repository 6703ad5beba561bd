# Warnings for project code only (third-party headers are included as system headers).
add_library(cvtocc_warnings INTERFACE)
target_compile_options(cvtocc_warnings INTERFACE
  $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wpedantic>
  $<$<CXX_COMPILER_ID:GNU>:-Wshadow=local>
  $<$<CXX_COMPILER_ID:GNU,Clang>:-Wnon-virtual-dtor -Wno-unused-parameter>
  # clang (the sanitizer build): its name for GCC's -Wshadow=local, and `, ##__VA_ARGS__` as GCC accepts it
  $<$<CXX_COMPILER_ID:Clang>:-Wshadow-uncaptured-local -Wno-gnu-zero-variadic-macro-arguments>
  $<$<AND:$<CXX_COMPILER_ID:GNU,Clang>,$<BOOL:${CVTOCC_WERROR}>>:-Werror>)
