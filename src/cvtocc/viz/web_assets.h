// The browser viewer's static files (src/cvtocc/viz/web: index.html, viewer.js, viewer.css, and three.js from
// the pinned npm package), compiled into the binary by cmake/CvtoccEmbedFiles.cmake.
#pragma once

#include <cstddef>
#include <vector>

namespace cvtocc {

struct WebAsset {
  const char* name;           ///< file name in the viewer folder
  const unsigned char* data;
  std::size_t size;
};

/// Every embedded file; three.min.js is absent when the build found no src/cvtocc/viz/web/node_modules.
const std::vector<WebAsset>& web_assets();

}  // namespace cvtocc
