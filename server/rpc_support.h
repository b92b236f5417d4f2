// What every gRPC handler of hazmapd shares: authorisation, finishing and
// logging a call, and the common messages to and from core types.
#pragma once

#include <array>
#include <chrono>
#include <string_view>
#include <type_traits>

#include <grpcpp/grpcpp.h>

#include "hazmap/v1/common.pb.h"
#include "hazmap/v1/map.pb.h"
#include "processing/core/region.h"
#include "server/auth.h"
#include "server/call_guard.h"
#include "server/core.h"
#include "server/work_pool.h"

namespace hazmap::server {

namespace pb = hazmap::v1;
using Clock = std::chrono::steady_clock;

Result<Principal> Authorize(grpc::CallbackServerContext* ctx, const TokenStore& tokens,
                            Role needed);
// Finishes a unary call and logs it.
void Done(grpc::ServerUnaryReactor* reactor, std::string_view method, Clock::time_point start,
          const Status& status);

// work(principal), or work() for handlers that need not know who calls; an
// exception it lets out is INTERNAL StatusOfCall.
template <typename Work>
Status CallWork(const Work& work, const Principal& who) {
  return StatusOfCall([&] {
    if constexpr (std::is_invocable_v<const Work&, const Principal&>)
      return work(who);
    else
      return work();
  });
}

// Authorises, then runs `work` (see CallWork) on the pool and finishes the
// call with the Status it returns.
template <typename Work>
grpc::ServerUnaryReactor* RunOnPool(grpc::CallbackServerContext* ctx, const char* method, Role role,
                                    const TokenStore& tokens, WorkPool& pool, Work work) {
  auto* reactor = ctx->DefaultReactor();
  const auto start = Clock::now();
  Result<Principal> who = Authorize(ctx, tokens, role);
  if (!who.ok()) {
    Done(reactor, method, start, who.status());
    return reactor;
  }
  pool.Submit([=, principal = *who] { Done(reactor, method, start, CallWork(work, principal)); });
  return reactor;
}

// As RunOnPool, but runs `work` at once on gRPC's thread: only for quick
// calls on the catalog's state (reading a job, an upload or the sessions;
// cancelling a job), which should not wait behind queries on the pool.
template <typename Work>
grpc::ServerUnaryReactor* RunHere(grpc::CallbackServerContext* ctx, const char* method, Role role,
                                  const TokenStore& tokens, Work work) {
  auto* reactor = ctx->DefaultReactor();
  const auto start = Clock::now();
  Result<Principal> who = Authorize(ctx, tokens, role);
  Done(reactor, method, start, who.ok() ? CallWork(work, *who) : who.status());
  return reactor;
}

void ToProto(const Eigen::Vector3d& v, pb::Vec3* out);
Eigen::Vector3d FromProto(const pb::Vec3& v);
Result<Region> RegionFromProto(const pb::Region& r);
uint32_t PackRgb(const std::array<uint8_t, 3>& c);
void ToProto(const AxisAlignedBox& b, pb::AxisAlignedBox* out);
void ToProto(const fusion::ImageEvidence& e, const std::string& mask_name, pb::ImageEvidence* out);
void ToProto(const fusion::LabelInstance& i, const LabelLayerView& layer, pb::LabelInstance* out);

}  // namespace hazmap::server
