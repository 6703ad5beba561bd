# The two commands of the README's quick start:
#   make demo   installs what is missing, builds, and runs the main job on the bundled synthetic default
#   make test   installs what is missing, builds, and runs the everyday test suite (ctest labels unit|op|smoke)
# Other targets: make build, make deps, make test-all (every label, slow included), make clean.

BUILD_DIR ?= build
BUILD_TYPE ?= Release
JOBS ?= 2
CMAKE_ARGS ?=
CTEST_LABELS ?= unit|op|smoke

.PHONY: demo test test-all build deps configure clean

deps:
	@bash scripts/install-deps.sh

configure: deps
	@cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=$(BUILD_TYPE) $(CMAKE_ARGS) >/dev/null

build: configure
	@cmake --build $(BUILD_DIR) -j$(JOBS)

# The main job: synthetic data, tiny CVT-Occ training, evaluation beside the class-prior baseline, pictures.
DEMO_DIR ?= work_dirs/demo

demo: build
	bash scripts/demo.sh $(BUILD_DIR) $(DEMO_DIR)

test: build
	cd $(BUILD_DIR) && ctest -L '$(CTEST_LABELS)' --output-on-failure -j$(JOBS)

test-all: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j$(JOBS)

clean:
	rm -rf $(BUILD_DIR)
