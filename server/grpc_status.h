// The one place where hazmap::Status becomes grpc::Status.
#pragma once

#include <grpcpp/support/status.h>

#include "processing/core/status.h"

namespace hazmap::server {

// Messages are truncated to 1 KiB so a runaway error cannot flood a client.
grpc::Status ToGrpcStatus(const Status& status);

}  // namespace hazmap::server
