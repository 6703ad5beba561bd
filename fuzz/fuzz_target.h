// The contract every reader is fuzzed against: on any input it returns, or it throws cvtocc::Error whose
// message is one line. Anything else (a crash, a hang, a leak, a sanitizer report, another exception type,
// a multi-line message) is a finding: libFuzzer stops and keeps the input.
//
// Each target (one <reader>_fuzzer.cpp) defines read_input(); fuzz_main.cpp holds libFuzzer's entry point.
#pragma once

#include <string>

namespace cvtocc::fuzz {

/// Reads `bytes` as the target's file format, as the CLI reads such a file.
void read_input(const std::string& bytes);

}  // namespace cvtocc::fuzz
