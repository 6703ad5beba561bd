# Warnings for project code only (third-party headers are included as system headers).
add_library(cvtocc_warnings INTERFACE)
target_compile_options(cvtocc_warnings INTERFACE
  $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wpedantic -Wshadow=local -Wnon-virtual-dtor
                                 -Wno-unused-parameter>
  $<$<AND:$<CXX_COMPILER_ID:GNU,Clang>,$<BOOL:${CVTOCC_WERROR}>>:-Werror>)
