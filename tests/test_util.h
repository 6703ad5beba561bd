// Helpers shared by the test suites.
#pragma once

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

namespace cvtocc::test {

/// A fresh, empty folder for the running test: build/test-tmp/<suite>.<test>.
inline std::filesystem::path temp_dir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::filesystem::path dir =
      std::filesystem::path(CVTOCC_TEST_TMP) / (std::string(info->test_suite_name()) + "." + info->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

/// Runs `body` and returns the message of the cvtocc::Error it throws (fails the test if none).
template <class F>
std::string error_message(F&& body) {
  try {
    body();
  } catch (const std::exception& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected an exception";
  return {};
}

}  // namespace cvtocc::test
