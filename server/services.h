// gRPC services of hazmapd: each handler validates, authorises, calls Core and
// maps the status. Heavy calls run on `pool`, never inside a reaction.
#pragma once

#include <memory>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <grpcpp/impl/codegen/service_type.h>

#include "server/auth.h"
#include "server/core.h"
#include "server/work_pool.h"

namespace hazmap::server {

struct ServiceOptions {
  uint32_t default_chunk_points = 65536;  // PointsInRegion chunk when the client sets none
  uint32_t max_chunk_points = 262144;     // keeps each chunk under the message limit
};

// Builds the hazmap services; register each with a ServerBuilder.
std::vector<std::unique_ptr<grpc::Service>> MakeServices(Core& core, const TokenStore& tokens,
                                                         WorkPool& pool,
                                                         const ServiceOptions& options);

// PlanningService (server/planning_service.cpp); MakeServices includes it.
std::unique_ptr<grpc::Service> MakePlanningService(Core& core, const TokenStore& tokens,
                                                   WorkPool& pool);

// HazardService (server/hazard_service.cpp); MakeServices includes it.
std::unique_ptr<grpc::Service> MakeHazardService(Core& core, const TokenStore& tokens,
                                                 WorkPool& pool);

}  // namespace hazmap::server
