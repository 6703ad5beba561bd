#include "cvtocc/core/error.h"

#include <gtest/gtest.h>

namespace cvtocc {
namespace {

TEST(Error, CarriesKindContextAndOneLine) {
  Error e = input_error("frame ", 12, " has no ego2global");
  e.add_context("scene 003").add_context("data/manifest.json");
  EXPECT_EQ(e.kind(), ErrorKind::Input);
  EXPECT_EQ(e.exit_code(), 1);
  EXPECT_EQ(std::string(e.what()), "data/manifest.json: scene 003: frame 12 has no ego2global");
  EXPECT_EQ(e.message(), "frame 12 has no ego2global");
  ASSERT_EQ(e.context().size(), 2u);
  EXPECT_EQ(e.context()[0], "data/manifest.json");
}

TEST(Error, UsageErrorsExitWithTwo) {
  EXPECT_EQ(usage_error("bad flag").exit_code(), 2);
  EXPECT_EQ(internal_error("bug").exit_code(), 1);
}

TEST(Error, NewlinesAreFlattened) {
  const Error e = input_error("line one\nline two");
  EXPECT_EQ(std::string(e.what()), "line one line two");
}

TEST(Error, WithContextWrapsForeignExceptions) {
  try {
    with_context("reading x.json", [] { throw std::out_of_range("key 'frames' not found"); });
    FAIL() << "expected a throw";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "reading x.json: key 'frames' not found");
    EXPECT_EQ(e.kind(), ErrorKind::Input);
  }
  try {
    with_context("outer", [] { throw usage_error("inner"); });
    FAIL() << "expected a throw";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "outer: inner");
    EXPECT_EQ(e.kind(), ErrorKind::Usage);
  }
  EXPECT_EQ(with_context("ok", [] { return 7; }), 7);
}

TEST(Error, CheckMacros) {
  EXPECT_NO_THROW(CVTOCC_CHECK(1 + 1 == 2, "never"));
  try {
    CVTOCC_CHECK(false, "file.npz: expected ", 3, " dims");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "file.npz: expected 3 dims");
  }
  try {
    CVTOCC_INTERNAL_CHECK(2 < 1, "detail");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::Internal);
    EXPECT_NE(std::string(e.what()).find("2 < 1 failed: detail"), std::string::npos);
  }
}

}  // namespace
}  // namespace cvtocc
