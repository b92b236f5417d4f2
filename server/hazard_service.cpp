// HazardService: validates, authorises (reader for queries, uploader for
// changes), calls Core on the work pool and maps the answers.
#include "hazmap/v1/hazard.grpc.pb.h"
#include "server/rpc_support.h"
#include "server/services.h"

namespace hazmap::server {
namespace {

using ::hazmap::server::FromProto;
using ::hazmap::server::ToProto;

void ToProto(const Eigen::Vector2d& v, pb::Vec2* out) {
  out->set_x(v.x());
  out->set_y(v.y());
}

void ToProto(const ihm::ShipCompartment& c, pb::ShipCompartment* out) {
  out->set_id(c.id);
  out->set_name(c.name);
  out->set_deck(c.deck);
  for (const Eigen::Vector2d& v : c.xy_m) ToProto(v, out->add_outline_m());
  out->set_z_lo_m(c.z_lo_m);
  out->set_z_hi_m(c.z_hi_m);
  out->set_source(c.source);
}

void ToProto(const ihm::ShipDefinition& d, pb::Ship* out) {
  out->set_name(d.name);
  out->set_frame0_x_m(d.frame.frame0_x_m());
  for (const ihm::FrameSpacing& s : d.frame.spacing()) {
    pb::FrameSpacing* f = out->add_frame_spacing();
    f->set_from_frame(s.first_frame);
    f->set_spacing_m(s.spacing_m);
  }
  for (const ihm::ShipDeck& k : d.frame.decks()) {
    pb::Deck* deck = out->add_decks();
    deck->set_name(k.name);
    for (const std::string& a : k.aliases) deck->add_aliases(a);
    deck->set_z_m(k.z_m);
  }
  out->set_top_deck_height_m(d.frame.top_deck_height_m());
  for (const ihm::ShipCompartment& c : d.compartments) ToProto(c, out->add_compartments());
  for (const ihm::ReferencePoint& p : d.reference_points) {
    pb::ReferencePoint* r = out->add_reference_points();
    r->set_name(p.name);
    ToProto(p.ship_m, r->mutable_ship_m());
  }
}

Result<ihm::ShipDefinition> FromProto(const pb::Ship& s) {
  std::vector<ihm::FrameSpacing> spacing;
  for (const pb::FrameSpacing& f : s.frame_spacing())
    spacing.push_back({f.from_frame(), f.spacing_m()});
  std::vector<ihm::ShipDeck> decks;
  for (const pb::Deck& k : s.decks())
    decks.push_back({k.name(), {k.aliases().begin(), k.aliases().end()}, k.z_m()});
  Result<ihm::ShipFrame> frame =
      ihm::ShipFrame::Make(s.frame0_x_m(), std::move(spacing), std::move(decks),
                           s.top_deck_height_m() > 0 ? s.top_deck_height_m() : 3.0);
  if (!frame.ok()) return frame.status();
  ihm::ShipDefinition d;
  d.name = s.name();
  d.frame = *frame;
  for (const pb::ShipCompartment& c : s.compartments()) {
    ihm::ShipCompartment sc;
    sc.name = c.name();
    sc.deck = c.deck();
    for (const pb::Vec2& v : c.outline_m()) sc.xy_m.emplace_back(v.x(), v.y());
    if (sc.xy_m.size() < 3)
      return InvalidArgument("compartment '" + sc.name + "' has fewer than 3 outline corners");
    sc.z_lo_m = c.z_lo_m();
    sc.z_hi_m = c.z_hi_m();
    if (!(sc.z_lo_m < sc.z_hi_m))
      return InvalidArgument("compartment '" + sc.name + "': z_lo_m must be below z_hi_m");
    sc.source = "drawing";
    d.compartments.push_back(std::move(sc));
  }
  for (const pb::ReferencePoint& r : s.reference_points()) {
    ihm::ReferencePoint p;
    p.name = r.name();
    p.ship_m = FromProto(r.ship_m());
    d.reference_points.push_back(p);
  }
  return d;
}

void ToProto(const storage::RegistrationRecord& r, pb::Registration* out) {
  out->set_session_id(r.session_id);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) out->add_t_ship_map(r.T_ship_map.matrix()(i, j));
  out->set_method(r.method);
  out->set_reference_session(r.reference_session);
  out->set_points(r.points);
  out->set_rms_m(r.rms_m);
  out->set_max_m(r.max_m);
  out->set_registered_by(r.registered_by);
  out->set_registered_at(r.registered_at);
}

void ToProto(const AxisAlignedBox& b, pb::AxisAlignedBox* out, bool finite_only) {
  if (finite_only && !(b.min_m.allFinite() && b.max_m.allFinite())) return;
  ToProto(b, out);
}

void ToProto(const ihm::Observation& o, const ihm::ShipDefinition& ship, pb::Observation* out) {
  out->set_kind(ihm::ObservationKindName(o.kind));
  out->set_session_id(o.session_id);
  out->set_instance(o.instance);
  out->set_class_name(o.class_name);
  out->set_points(o.points);
  out->set_confidence(o.confidence);
  out->set_species(o.species);
  out->set_rank(o.rank);
  out->set_peak_value(o.peak_value);
  ToProto(o.position_ship_m, out->mutable_position_ship_m());
  ToProto(o.bounds_ship_m, out->mutable_bounds_ship_m());
  if (o.compartment >= 0) out->set_compartment(ship.compartments[size_t(o.compartment)].name);
  out->set_where(o.where);
  for (const fusion::ImageEvidence& e : o.images) ToProto(e, "", out->add_images());
}

void ToProto(const ItemAnswer& a, const ihm::ShipDefinition& ship, pb::HazardItem* out) {
  pb::IhmItem* it = out->mutable_item();
  const ihm::IhmItem& i = a.item;
  it->set_id(i.id);
  it->set_document_id(i.document_id);
  it->set_row(uint32_t(i.row));
  it->set_part(i.part);
  it->set_number(i.number);
  it->set_name(i.name);
  it->set_location(i.location);
  it->set_material_text(i.material_text);
  it->set_material(i.material);
  it->set_parts_where_used(i.parts_where_used);
  it->set_has_quantity(i.quantity.has_value());
  it->set_quantity(i.quantity.value_or(0));
  it->set_unit(i.unit);
  it->set_status(i.status);
  it->set_source_document(i.source_document);
  it->set_source_page(i.source_page);
  it->set_remarks(i.remarks);
  pb::ItemLocation* loc = out->mutable_location();
  const ihm::ResolvedLocation& r = a.location;
  loc->set_resolved(r.place.has_value());
  loc->set_precision(r.precision);
  loc->set_reason(r.reason);
  if (r.parsed.compartment >= 0)
    loc->set_compartment(ship.compartments[size_t(r.parsed.compartment)].name);
  if (r.parsed.deck >= 0) loc->set_deck(ship.frame.decks()[size_t(r.parsed.deck)].name);
  loc->set_has_frames(r.parsed.frame_lo.has_value());
  loc->set_frame_lo(r.parsed.frame_lo.value_or(0));
  loc->set_frame_hi(r.parsed.frame_hi.value_or(0));
  loc->set_side(ihm::ShipSideName(r.parsed.side));
  for (const std::string& w : r.parsed.unparsed) loc->add_unparsed(w);
  if (r.place) ToProto(r.place->Bounds(), loc->mutable_bounds_ship_m(), true);
  for (const storage::IhmLinkRecord& l : a.links) {
    pb::IhmLink* o = out->add_links();
    o->set_id(l.id);
    o->set_kind(l.kind);
    o->set_session_id(l.session_id);
    o->set_target(l.target);
    o->set_species(l.species);
    if (l.kind == "region") ToProto(l.region_ship_m, o->mutable_region_ship_m());
    o->set_method(l.method);
    o->set_rule(l.rule);
    o->set_state(storage::StateName(l.state));
    o->set_linked_by(l.linked_by);
    o->set_linked_at(l.linked_at);
    o->set_note(l.note);
  }
  for (const ihm::Observation& o : a.evidence) ToProto(o, ship, out->add_evidence());
  out->set_scanned(a.scanned);
}

class HazardServiceImpl final : public pb::HazardService::CallbackService {
 public:
  HazardServiceImpl(Core& core, const TokenStore& tokens, WorkPool& pool)
      : core_(core), tokens_(tokens), pool_(pool) {}

  grpc::ServerUnaryReactor* PutShip(grpc::CallbackServerContext* ctx, const pb::Ship* req,
                                    pb::Ship* resp) override {
    return Run(ctx, "PutShip", Role::kUploader, [=, this](const Principal&) -> Status {
      HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition d, FromProto(*req));
      HAZMAP_RETURN_IF_ERROR(core_.hazards().PutShip(d));
      HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition stored, core_.hazards().GetShip(d.name));
      ToProto(stored, resp);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* GetShip(grpc::CallbackServerContext* ctx, const pb::GetShipRequest* req,
                                    pb::Ship* resp) override {
    return Run(ctx, "GetShip", Role::kReader, [=, this](const Principal&) -> Status {
      HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition d, core_.hazards().GetShip(req->name()));
      ToProto(d, resp);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* RegisterSession(grpc::CallbackServerContext* ctx,
                                            const pb::RegisterSessionRequest* req,
                                            pb::Registration* resp) override {
    return Run(ctx, "RegisterSession", Role::kUploader, [=, this](const Principal& who) -> Status {
      RegisterOptions o;
      for (const pb::ReferencePoint& p : req->points()) {
        if (!p.has_map_m())
          return InvalidArgument("reference point '" + p.name() + "' has no map_m");
        ihm::ReferencePoint r;
        r.name = p.name();
        r.map_m = FromProto(p.map_m());
        if (p.has_ship_m()) r.ship_m = FromProto(p.ship_m());
        o.points.push_back(r);
      }
      o.reference_session = req->reference_session();
      if (req->max_rms_m() > 0) o.fit.max_rms_m = req->max_rms_m();
      HAZMAP_ASSIGN_OR_RETURN(storage::RegistrationRecord r,
                              core_.hazards().RegisterSession(req->session_id(), o, who.name));
      ToProto(r, resp);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* NameCompartment(grpc::CallbackServerContext* ctx,
                                            const pb::NameCompartmentRequest* req,
                                            pb::ShipCompartment* resp) override {
    return Run(ctx, "NameCompartment", Role::kUploader, [=, this](const Principal&) -> Status {
      HAZMAP_ASSIGN_OR_RETURN(
          ihm::ShipCompartment c,
          core_.hazards().NameCompartment(req->session_id(), req->floor_z_m(),
                                          req->compartment_id(), req->name(), req->deck()));
      ToProto(c, resp);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* ImportIhm(grpc::CallbackServerContext* ctx,
                                      const pb::ImportIhmRequest* req,
                                      pb::ImportIhmResponse* resp) override {
    return Run(ctx, "ImportIhm", Role::kUploader, [=, this](const Principal& who) -> Status {
      HAZMAP_ASSIGN_OR_RETURN(
          IhmImport r, core_.hazards().ImportIhm(req->ship(), req->format(), req->document_name(),
                                                 req->content(), !req->skip_bad_rows(), who.name));
      resp->set_document_id(r.document_id);
      resp->set_rows(r.rows);
      resp->set_imported(r.imported);
      resp->set_unresolved(r.unresolved);
      for (const ingest::IhmRowError& e : r.errors) {
        pb::IhmRowError* o = resp->add_errors();
        o->set_row(uint32_t(e.row));
        o->set_column(e.column);
        o->set_message(e.message);
      }
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* LinkByRules(grpc::CallbackServerContext* ctx,
                                        const pb::LinkByRulesRequest* req,
                                        pb::LinkByRulesResponse* resp) override {
    return Run(ctx, "LinkByRules", Role::kUploader, [=, this](const Principal& who) -> Status {
      HAZMAP_ASSIGN_OR_RETURN(uint64_t n,
                              core_.hazards().LinkByRules(req->ship(), "rule (" + who.name + ")"));
      resp->set_links_added(n);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* Link(grpc::CallbackServerContext* ctx, const pb::LinkRequest* req,
                                 pb::LinkResponse* resp) override {
    return Run(ctx, "Link", Role::kUploader, [=, this](const Principal& who) -> Status {
      storage::IhmLinkRecord l;
      l.item_id = req->item_id();
      l.linked_by = who.name;
      l.note = req->note();
      switch (req->target_case()) {
        case pb::LinkRequest::kInstance:
          l.kind = "instance";
          l.session_id = req->instance().session_id();
          l.target = req->instance().instance();
          break;
        case pb::LinkRequest::kHotspot:
          l.kind = "hotspot";
          l.session_id = req->hotspot().session_id();
          l.species = req->hotspot().species();
          l.target = req->hotspot().rank();
          break;
        case pb::LinkRequest::kCompartmentId:
          l.kind = "compartment";
          l.target = req->compartment_id();
          break;
        case pb::LinkRequest::kRegionShipM:
          l.kind = "region";
          l.region_ship_m = {FromProto(req->region_ship_m().min_m()),
                             FromProto(req->region_ship_m().max_m())};
          break;
        default:
          return InvalidArgument(
              "a link needs a target: instance, hotspot, compartment_id or "
              "region_ship_m");
      }
      HAZMAP_ASSIGN_OR_RETURN(int64_t id, core_.hazards().LinkItem(req->ship(), l));
      resp->set_link_id(id);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* SetLinkState(grpc::CallbackServerContext* ctx,
                                         const pb::SetLinkStateRequest* req,
                                         pb::SetLinkStateResponse*) override {
    return Run(ctx, "SetLinkState", Role::kUploader, [=, this](const Principal& who) -> Status {
      return core_.hazards().SetLinkState(
          req->link_id(),
          req->rejected() ? storage::LinkState::kRejected : storage::LinkState::kActive, who.name,
          req->note());
    });
  }

  grpc::ServerUnaryReactor* QueryHazards(grpc::CallbackServerContext* ctx,
                                         const pb::QueryHazardsRequest* req,
                                         pb::QueryHazardsResponse* resp) override {
    return Run(ctx, "QueryHazards", Role::kReader, [=, this](const Principal&) -> Status {
      HazardQuery q;
      q.ship = req->ship();
      q.compartment = req->compartment();
      q.deck = req->deck();
      if (req->has_frames()) {
        q.frame_lo = req->frame_lo();
        q.frame_hi = req->frame_hi();
      }
      q.materials.assign(req->materials().begin(), req->materials().end());
      q.classes.assign(req->classes().begin(), req->classes().end());
      if (req->has_region_ship_m())
        q.region_ship_m = AxisAlignedBox{FromProto(req->region_ship_m().min_m()),
                                         FromProto(req->region_ship_m().max_m())};
      q.include_unresolved = req->include_unresolved();
      HAZMAP_ASSIGN_OR_RETURN(HazardAnswer a, core_.hazards().QueryHazards(q));
      ToProto(a.ship, resp->mutable_ship());
      for (const ItemAnswer& i : a.items) ToProto(i, a.ship, resp->add_items());
      for (const ihm::Observation& o : a.unlisted) ToProto(o, a.ship, resp->add_unlisted());
      for (const storage::IhmDocumentRecord& d : a.documents) {
        pb::IhmDocument* o = resp->add_documents();
        o->set_id(d.id);
        o->set_name(d.name);
        o->set_format(d.format);
        o->set_sha256(d.sha256);
        o->set_rows(d.rows);
        o->set_items(d.items);
        o->set_imported_by(d.imported_by);
        o->set_imported_at(d.imported_at);
      }
      for (const storage::RegistrationRecord& r : a.registrations)
        ToProto(r, resp->add_registrations());
      return Status::Ok();
    });
  }

 private:
  template <typename Work>
  grpc::ServerUnaryReactor* Run(grpc::CallbackServerContext* ctx, const char* method, Role role,
                                Work work) {
    return RunOnPool(ctx, method, role, tokens_, pool_, work);
  }

  Core& core_;
  const TokenStore& tokens_;
  WorkPool& pool_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeHazardService(Core& core, const TokenStore& tokens,
                                                 WorkPool& pool) {
  return std::make_unique<HazardServiceImpl>(core, tokens, pool);
}

}  // namespace hazmap::server
