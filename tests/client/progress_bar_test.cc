#include "client/progress_bar.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace flatvpr::client {
namespace {

TEST(ProgressBar, RendersFilledCellsAndPercent) {
  EXPECT_EQ(ProgressBar::Render("up", 0.45, "9/20"), "up  [#########-----------]  45%  9/20");
  EXPECT_EQ(ProgressBar::Render("up", 0.0, ""), "up  [--------------------]   0%  ");
  EXPECT_EQ(ProgressBar::Render("up", 1.0, "done"), "up  [####################] 100%  done");
}

TEST(ProgressBar, ClampsOutOfRangeAndNanFractions) {
  EXPECT_EQ(ProgressBar::Render("x", 1.7, ""), ProgressBar::Render("x", 1.0, ""));
  EXPECT_EQ(ProgressBar::Render("x", -0.5, ""), ProgressBar::Render("x", 0.0, ""));
  EXPECT_EQ(ProgressBar::Render("x", std::nan(""), ""), ProgressBar::Render("x", 0.0, ""));
}

TEST(ProgressBar, OnANonTerminalPrintsOneSummaryLineAtFinish) {
  std::FILE* file = std::tmpfile();
  ASSERT_NE(file, nullptr);
  {
    ProgressBar bar(file, "job");
    bar.Update(0.25, "a");
    bar.Update(0.5, "b");
    bar.Finish("done");
    bar.Finish("again");  // idempotent
  }
  std::rewind(file);
  char buffer[256] = {};
  const size_t read = std::fread(buffer, 1, sizeof(buffer) - 1, file);
  std::fclose(file);
  EXPECT_EQ(std::string(buffer, read), "job  [##########----------]  50%  done\n");
}

}  // namespace
}  // namespace flatvpr::client
