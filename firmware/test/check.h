// A minimal test harness: CHECK records a failure with file:line and goes on.
#ifndef HPS_TEST_CHECK_H
#define HPS_TEST_CHECK_H

#include <cstdio>
#include <string>

namespace check {
inline int& failures() {
  static int n = 0;
  return n;
}
inline int& checks() {
  static int n = 0;
  return n;
}
}  // namespace check

#define CHECK_MSG(cond, msg)                                                              \
  do {                                                                                    \
    check::checks()++;                                                                    \
    if (!(cond)) {                                                                        \
      check::failures()++;                                                                \
      std::fprintf(stderr, "%s:%d: CHECK(%s) failed: %s\n", __FILE__, __LINE__, #cond,    \
                   std::string(msg).c_str());                                             \
    }                                                                                     \
  } while (0)
#define CHECK(cond) CHECK_MSG(cond, "")

#endif
