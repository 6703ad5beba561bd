# Pictures: BEV class maps, voxel views, camera montages, training curves (OpenCV, PNG); the browser viewer's
# writer (`cvtocc view`) with its page sources under web/ compiled in (cmake/CvtoccEmbedFiles.cmake).
set(CVTOCC_WEB_DIR "${CMAKE_CURRENT_SOURCE_DIR}/web")
set(web_names index.html viewer.js viewer.css)
set(web_files "${CVTOCC_WEB_DIR}/index.html" "${CVTOCC_WEB_DIR}/viewer.js" "${CVTOCC_WEB_DIR}/viewer.css")
# three.js comes from the npm package pinned in web/package.json (`npm ci --prefix src/cvtocc/viz/web`, which
# scripts/install-deps.sh runs); without it the viewer command says how to get it.
set(CVTOCC_THREE_JS "${CVTOCC_WEB_DIR}/node_modules/three/build/three.min.js")
if(EXISTS "${CVTOCC_THREE_JS}")
  list(APPEND web_names three.min.js LICENSE.three.txt)
  list(APPEND web_files "${CVTOCC_THREE_JS}" "${CVTOCC_WEB_DIR}/node_modules/three/LICENSE")
  set(CVTOCC_HAVE_THREE_JS ON PARENT_SCOPE)
else()
  message(STATUS "cvtocc: ${CVTOCC_THREE_JS} not found: `cvtocc view` will ask for `npm ci --prefix src/cvtocc/viz/web`")
  set(CVTOCC_HAVE_THREE_JS OFF PARENT_SCOPE)
endif()
set(web_assets_cpp "${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp")
string(REPLACE ";" "|" web_names_arg "${web_names}")  # '|'-separated: no list separator on a command line
string(REPLACE ";" "|" web_files_arg "${web_files}")
add_custom_command(
  OUTPUT "${web_assets_cpp}"
  COMMAND ${CMAKE_COMMAND} "-DOUT=${web_assets_cpp}" "-DNAMES=${web_names_arg}" "-DFILES=${web_files_arg}"
          -P "${PROJECT_SOURCE_DIR}/cmake/CvtoccEmbedFiles.cmake"
  DEPENDS ${web_files} "${PROJECT_SOURCE_DIR}/cmake/CvtoccEmbedFiles.cmake"
  COMMENT "embedding the viewer's web files"
  VERBATIM)
cvtocc_add_layer(viz
  SOURCES renders.cpp charts.cpp web_viewer.cpp "${web_assets_cpp}"
  DEPENDS cvtocc::eval
  PRIVATE_DEPENDS nlohmann_json::nlohmann_json)
