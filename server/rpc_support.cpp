#include "server/rpc_support.h"

#include "server/grpc_status.h"
#include "server/log.h"

namespace hazmap::server {

Result<Principal> Authorize(grpc::CallbackServerContext* ctx, const TokenStore& tokens,
                            Role needed) {
  const auto& md = ctx->client_metadata();
  const auto it = md.find("authorization");
  const std::string_view value =
      it == md.end() ? std::string_view() : std::string_view(it->second.data(), it->second.size());
  return tokens.Authorize(value, needed);
}

// Finishes a unary call and logs it.
void Done(grpc::ServerUnaryReactor* reactor, std::string_view method, Clock::time_point start,
          const Status& status) {
  const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
  Log(status.ok() ? LogLevel::kInfo : LogLevel::kWarn, "rpc",
      {{"method", std::string(method)},
       {"code", StatusCodeName(status.code())},
       {"ms", std::to_string(ms)},
       {"error", status.message()}});
  reactor->Finish(ToGrpcStatus(status));
}

void ToProto(const Eigen::Vector3d& v, pb::Vec3* out) {
  out->set_x(v.x());
  out->set_y(v.y());
  out->set_z(v.z());
}

Eigen::Vector3d FromProto(const pb::Vec3& v) { return {v.x(), v.y(), v.z()}; }

Result<Region> RegionFromProto(const pb::Region& r) {
  if (r.has_aabb()) {
    if (!r.aabb().has_min_m() || !r.aabb().has_max_m()) {
      return InvalidArgument("region.aabb needs min_m and max_m");
    }
    return Region::FromAxisAligned({FromProto(r.aabb().min_m()), FromProto(r.aabb().max_m())});
  }
  if (r.has_obb()) {
    const auto& q = r.obb().rotation();
    return Region::FromOriented({FromProto(r.obb().center_m()), FromProto(r.obb().half_extents_m()),
                                 Eigen::Quaterniond(q.w(), q.x(), q.y(), q.z())});
  }
  return InvalidArgument("region must be an aabb or an obb");
}

uint32_t PackRgb(const std::array<uint8_t, 3>& c) {
  return uint32_t(c[0]) << 16 | uint32_t(c[1]) << 8 | uint32_t(c[2]);
}

void ToProto(const AxisAlignedBox& b, pb::AxisAlignedBox* out) {
  ToProto(b.min_m, out->mutable_min_m());
  ToProto(b.max_m, out->mutable_max_m());
}

void ToProto(const fusion::LabelInstance& i, const LabelLayerView& layer, pb::LabelInstance* out) {
  out->set_id(i.id);
  out->set_label(i.label);
  out->set_name(layer.ClassName(i.label));
  ToProto(i.bounds_m, out->mutable_bounds());
  ToProto(i.centroid_m, out->mutable_centroid_m());
  out->set_points(i.points);
  out->set_voxels(i.voxels);
  out->set_mean_confidence(i.mean_confidence);
}

void ToProto(const fusion::ImageEvidence& e, const std::string& mask_name, pb::ImageEvidence* out) {
  out->set_image(e.image);
  out->set_path(e.image_path);
  out->set_stamp_s(e.stamp_s);
  out->set_u_min(uint32_t(e.u_min));
  out->set_v_min(uint32_t(e.v_min));
  out->set_u_max(uint32_t(e.u_max));
  out->set_v_max(uint32_t(e.v_max));
  out->set_voxels(e.voxels);
  out->set_mask_label(e.mask_label);
  out->set_mask_name(mask_name);
  out->set_mask_share(e.mask_share);
  out->set_mask_confidence(e.mask_confidence);
}

}  // namespace hazmap::server
