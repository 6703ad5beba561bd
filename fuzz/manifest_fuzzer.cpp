// The dataset manifest (data/manifest), validated as `load_manifest` validates it.
#include "cvtocc/data/manifest.h"
#include "fuzz_target.h"

void cvtocc::fuzz::read_input(const std::string& bytes) {
  const auto m = parse_manifest(bytes, "fuzz/manifest.json", "fuzz");
  for (const auto* s : m.scenes_of("")) m.scene(s->name);
}
