// The server's boundaries, a call's handler and a job, run their work through
// StatusOfCall: a bug there fails that call, not the whole process.
#pragma once

#include <exception>
#include <string>

#include "processing/core/status.h"

namespace hazmap::server {

// f() (a Status), with any exception it lets out as INTERNAL naming it. Bad
// input never gets here as an exception: the readers and checks return it.
template <typename F>
Status StatusOfCall(const F& f) {
  try {
    return f();
  } catch (const std::exception& e) {
    return Internal(std::string("unexpected exception (a bug; please report it): ") + e.what());
  } catch (...) {
    return Internal("unexpected exception (a bug; please report it)");
  }
}

}  // namespace hazmap::server
