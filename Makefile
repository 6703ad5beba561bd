# The two commands of the README's quick start:
#   make demo   installs what is missing, builds, and runs the main job on the bundled synthetic default
#   make test   installs what is missing, builds, and runs the everyday test suite (ctest labels unit|op|smoke|browser)
# Other targets: make build, make deps, make test-all (every label, slow included), make clean,
#   make python     cvtocc's ops as a PyTorch extension (python/cvtocc_ops) for PYTHON's torch (default Debian's)
#   make test-asan  the core, geometry, data, config and eval suites and the fuzz regressions under
#                   AddressSanitizer + UndefinedBehaviorSanitizer (clang, build folder build-asan)
#   make fuzz       each libFuzzer target of fuzz/ for FUZZ_SECONDS (default 60) in the same build folder

BUILD_DIR ?= build
BUILD_TYPE ?= Release
JOBS ?= 2
CMAKE_ARGS ?=
CTEST_LABELS ?= unit|op|smoke|browser

PYTHON ?= /usr/bin/python3

.PHONY: demo test test-all build deps configure clean configure-asan test-asan fuzz python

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

# import cvtocc_ops with python/ on PYTHONPATH (its tests run in `make test`, as ctest's python.ops).
python: deps
	@PYTHON=$(PYTHON) bash python/build_and_test.sh --build-only

test-all: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j$(JOBS)

# The sanitizer build: clang, ASan + UBSan (+ LeakSanitizer), coverage for libFuzzer, in a folder of its own.
SAN_BUILD_DIR ?= build-asan
FUZZ_SECONDS ?= 60
SAN_TESTS = core_tests geometry_tests data_tests config_tests eval_tests
FUZZERS = npz_fuzzer npy_fuzzer safetensors_fuzzer manifest_fuzzer config_fuzzer prediction_fuzzer write_seeds
SAN_ENV = ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:detect_stack_use_after_return=1 \
          UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 OMP_NUM_THREADS=2

configure-asan:
	@bash scripts/install-deps.sh --sanitizers
	@cmake -S . -B $(SAN_BUILD_DIR) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
	  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only" -DCVTOCC_SANITIZE=address,undefined \
	  -DCVTOCC_BUILD_FUZZ=ON -DCVTOCC_FUZZ_SECONDS=$(FUZZ_SECONDS) >/dev/null

test-asan: configure-asan
	@cmake --build $(SAN_BUILD_DIR) -j$(JOBS) --target $(SAN_TESTS) $(FUZZERS)
	cd $(SAN_BUILD_DIR) && $(SAN_ENV) ctest -L 'unit|fuzz-regression' --output-on-failure -j$(JOBS)

fuzz: configure-asan
	@cmake --build $(SAN_BUILD_DIR) -j$(JOBS) --target $(FUZZERS)
	cd $(SAN_BUILD_DIR) && $(SAN_ENV) ctest -L '^fuzz$$' --output-on-failure

clean:
	rm -rf $(BUILD_DIR) $(SAN_BUILD_DIR)
