# Google Benchmark programs (CVTOCC_BUILD_BENCH): micro-benchmarks of the custom ops against their references.
find_package(benchmark REQUIRED)
add_executable(ops_bench ops_bench.cpp)
target_link_libraries(ops_bench PRIVATE cvtocc::ops benchmark::benchmark cvtocc_warnings)
cvtocc_use_pch(ops_bench)
