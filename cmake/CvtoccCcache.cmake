# Use ccache when it is installed. The sloppiness settings let ccache cache objects that are built with a
# precompiled header (GCC's PCH embeds timestamps and predefined macros).
find_program(CVTOCC_CCACHE ccache)
if(CVTOCC_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER
      "${CMAKE_COMMAND};-E;env;CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime;CCACHE_CPP2=true;${CVTOCC_CCACHE}")
  message(STATUS "cvtocc: ccache ${CVTOCC_CCACHE}")
endif()
