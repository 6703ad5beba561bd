#include "cvtocc/core/progress.h"

#include <cstdio>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

namespace cvtocc {
namespace {

TEST(Progress, FormatDuration) {
  EXPECT_EQ(format_duration(0), "00:00");
  EXPECT_EQ(format_duration(125), "02:05");
  EXPECT_EQ(format_duration(3725), "1:02:05");
  EXPECT_EQ(format_duration(-1), "--:--");
  EXPECT_EQ(format_duration(1.0 / 0.0), "--:--");
}

TEST(Progress, FormatRate) {
  EXPECT_EQ(format_rate(12.34), "12.3 it/s");
  EXPECT_EQ(format_rate(0.25, "frame"), "4.0 s/frame");
  EXPECT_EQ(format_rate(0), "? it/s");
}

TEST(Progress, StatusLineAndNonTerminalOutput) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    ProgressBar bar("synth", 10, "frame", f);
    for (int i = 0; i < 5; ++i) bar.advance();
    bar.set_postfix("scene 2");
    const std::string line = bar.status_line();
    EXPECT_NE(line.find("synth ["), std::string::npos) << line;
    EXPECT_NE(line.find("5/10  50%"), std::string::npos) << line;
    EXPECT_NE(line.find("frame/s"), std::string::npos) << line;
    EXPECT_NE(line.find("ETA"), std::string::npos) << line;
    EXPECT_NE(line.find("scene 2"), std::string::npos) << line;
    bar.advance(5);
  }
  std::rewind(f);
  std::string text;
  char buf[4096];
  while (size_t n = std::fread(buf, 1, sizeof buf, f)) text.append(buf, n);
  std::fclose(f);
  // Not a terminal: no carriage returns; a loop this short prints only its final line.
  EXPECT_EQ(text.find('\r'), std::string::npos);
  EXPECT_NE(text.find("10/10 100%"), std::string::npos) << text;
  int lines = 0;
  for (char c : text) lines += c == '\n';
  EXPECT_EQ(lines, 1) << text;
}

TEST(Progress, UnknownTotal) {
  std::FILE* f = std::tmpfile();
  ProgressBar bar("train", 0, "it", f);
  bar.advance(3);
  EXPECT_EQ(bar.status_line().find('%'), std::string::npos);
  EXPECT_NE(bar.status_line().find("train 3 "), std::string::npos) << bar.status_line();
  bar.finish();
  std::fclose(f);
}

}  // namespace
}  // namespace cvtocc
