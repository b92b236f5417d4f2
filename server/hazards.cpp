#include "server/hazards.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>
#include <tuple>
#include <unordered_set>

#include "ingest/sha256.h"
#include "processing/core/voxel_key.h"
#include "processing/ihm/hazard_materials.h"

namespace hazmap::server {
namespace {

// Boxes that share volume (touching faces do not count: a deck's band ends
// where the next begins).
bool Overlaps(const AxisAlignedBox& a, const AxisAlignedBox& b) {
  return (a.min_m.array() < b.max_m.array()).all() && (b.min_m.array() < a.max_m.array()).all();
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

}  // namespace

Hazards::Hazards(const CoreOptions& options, storage::Catalog& catalog, MapCache& cache,
                 MapQueries& maps)
    : options_(options), catalog_(catalog), cache_(cache), maps_(maps) {}

Status Hazards::PutShip(const ihm::ShipDefinition& ship) {
  if (ship.name.empty()) return InvalidArgument("the ship has no name");
  for (const ihm::ShipCompartment& c : ship.compartments)
    if (ship.frame.FindDeck(c.deck) < 0)
      return InvalidArgument("compartment '" + c.name + "' stands on deck '" + c.deck +
                             "', which the ship does not have");
  return catalog_.PutShipDefinition(ship);
}

Result<ihm::ShipDefinition> Hazards::GetShip(const std::string& ship) {
  HAZMAP_ASSIGN_OR_RETURN(std::optional<ihm::ShipDefinition> d, catalog_.GetShipDefinition(ship));
  if (!d)
    return NotFound("ship '" + ship +
                    "' has no frame defined; send its definition first (hazmap ihm ship FILE)");
  return std::move(*d);
}

Result<PointCloud> Hazards::MapSample(const std::string& session_id, double voxel_m) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const storage::PointGrid> grid, cache_.Map(session));
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::MapRecord> rec, catalog_.GetMap(session_id));
  if (!rec) return FailedPrecondition("session " + session_id + " has no map yet");
  HAZMAP_ASSIGN_OR_RETURN(Region all,
                          Region::FromAxisAligned({rec->bounds_min_m, rec->bounds_max_m}));
  PointCloud out;
  std::unordered_set<uint64_t> seen;
  grid->VisitRegion(all, 1 << 16, UINT64_MAX, [&](const PointCloud& chunk) {
    for (const Eigen::Vector3f& p : chunk.xyz_m)
      if (seen.insert(VoxelKeyOf(p.cast<double>(), voxel_m)).second) out.xyz_m.push_back(p);
    return true;
  });
  return out;
}

Result<storage::RegistrationRecord> Hazards::RegisterSession(const std::string& session_id,
                                                             const RegisterOptions& options,
                                                             const std::string& by) {
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition ship, GetShip(session.ship));
  std::vector<ihm::ReferencePoint> points = options.points;
  for (ihm::ReferencePoint& p : points) {
    if (!p.ship_m.isZero()) continue;
    const auto it = std::find_if(ship.reference_points.begin(), ship.reference_points.end(),
                                 [&](const ihm::ReferencePoint& r) { return r.name == p.name; });
    if (it == ship.reference_points.end())
      return InvalidArgument("reference point '" + p.name +
                             "' has no ship coordinates and the ship has no mark of that name");
    p.ship_m = it->ship_m;
  }
  storage::RegistrationRecord rec;
  rec.session_id = session_id;
  rec.registered_by = by;
  if (options.reference_session.empty()) {
    HAZMAP_ASSIGN_OR_RETURN(ihm::Registration fit, ihm::RegisterByPoints(points, options.fit));
    rec.T_ship_map = fit.T_ship_map;
    rec.method = "points";
    rec.points = uint32_t(points.size());
    rec.rms_m = fit.rms_m;
    rec.max_m = fit.max_m;
  } else {
    if (options.reference_session == session_id)
      return InvalidArgument("a session cannot be aligned to itself");
    Result<std::optional<storage::RegistrationRecord>> ref =
        catalog_.GetRegistration(options.reference_session);
    if (!ref.ok()) return ref.status();
    if (!*ref)
      return FailedPrecondition("reference session " + options.reference_session +
                                " is not registered to the ship yet");
    HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord ref_session,
                            catalog_.GetSession(options.reference_session));
    if (ref_session.ship != session.ship)
      return InvalidArgument("reference session " + options.reference_session + " is of ship '" +
                             ref_session.ship + "', not '" + session.ship + "'");
    // T_ref_map guess: from the points if given, else the frames taken as one.
    Eigen::Isometry3d guess = Eigen::Isometry3d::Identity();
    if (!points.empty()) {
      HAZMAP_ASSIGN_OR_RETURN(ihm::Registration fit, ihm::RegisterByPoints(points, options.fit));
      guess = (*ref)->T_ship_map.inverse() * fit.T_ship_map;
    }
    const double voxel = options.alignment.source_voxel_m;
    HAZMAP_ASSIGN_OR_RETURN(PointCloud source, MapSample(session_id, voxel));
    HAZMAP_ASSIGN_OR_RETURN(PointCloud target, MapSample(options.reference_session, voxel));
    HAZMAP_ASSIGN_OR_RETURN(reconstruction::MapAlignment a,
                            reconstruction::AlignMaps(source, target, guess, options.alignment));
    rec.T_ship_map = (*ref)->T_ship_map * a.T_target_source;
    rec.method = "map";
    rec.reference_session = options.reference_session;
    rec.points = uint32_t(source.size());
    rec.rms_m = a.rms_residual_m;
    rec.max_m = options.alignment.residuals_m.back();
  }
  HAZMAP_RETURN_IF_ERROR(catalog_.PutRegistration(rec));
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::RegistrationRecord> stored,
                          catalog_.GetRegistration(session_id));
  return *stored;
}

Result<ihm::ShipCompartment> Hazards::NameCompartment(const std::string& session_id,
                                                      double floor_z_m, uint32_t id,
                                                      const std::string& name,
                                                      const std::string& deck) {
  if (name.empty()) return InvalidArgument("the compartment needs a name");
  HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord session, catalog_.GetSession(session_id));
  HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition ship, GetShip(session.ship));
  const int deck_index = ship.frame.FindDeck(deck);
  if (deck_index < 0) return InvalidArgument("the ship has no deck '" + deck + "'");
  HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::RegistrationRecord> reg,
                          catalog_.GetRegistration(session_id));
  if (!reg)
    return FailedPrecondition("session " + session_id +
                              " is not registered to the ship; register it first");
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::DeckRecord> decks, catalog_.ListDecks(session_id));
  for (const storage::DeckRecord& d : decks) {
    if (std::abs(d.floor_z_m - floor_z_m) > 1e-6) continue;
    for (const planning::DeckCompartment& c : d.deck.compartments) {
      if (c.id != id) continue;
      ihm::ShipCompartment out;
      out.name = name;
      out.deck = ship.frame.decks()[size_t(deck_index)].name;
      out.source = "planning";
      for (const Eigen::Vector2d& v :
           {Eigen::Vector2d(c.lo_m.x(), c.lo_m.y()), Eigen::Vector2d(c.hi_m.x(), c.lo_m.y()),
            Eigen::Vector2d(c.hi_m.x(), c.hi_m.y()), Eigen::Vector2d(c.lo_m.x(), c.hi_m.y())})
        out.xy_m.push_back((reg->T_ship_map * Eigen::Vector3d(v.x(), v.y(), floor_z_m)).head<2>());
      std::tie(out.z_lo_m, out.z_hi_m) = ship.frame.DeckBand(deck_index);
      return catalog_.PutCompartment(session.ship, out);
    }
    return NotFound("deck at " + std::to_string(floor_z_m) + " m of session " + session_id +
                    " has no compartment " + std::to_string(id));
  }
  return NotFound("session " + session_id + " has no compartments at floor " +
                  std::to_string(floor_z_m) +
                  " m; run Compartments (hazmap plan compartments) first");
}

Result<IhmImport> Hazards::ImportIhm(const std::string& ship, const std::string& format,
                                     const std::string& name, const std::string& content,
                                     bool all_or_nothing, const std::string& by) {
  if (ship.empty()) return InvalidArgument("name the ship the IHM is of");
  Result<ingest::IhmDocument> doc =
      format == "csv"    ? ingest::ParseIhmCsv(content)
      : format == "json" ? ingest::ParseIhmJson(content)
                         : Result<ingest::IhmDocument>(
                               InvalidArgument("format is csv or json, not '" + format + "'"));
  if (!doc.ok()) return doc.status();
  IhmImport out;
  out.rows = doc->rows;
  out.errors = doc->errors;
  if (!doc->errors.empty() && all_or_nothing) {
    std::string msg = std::to_string(doc->errors.size()) + " of " + std::to_string(doc->rows) +
                      " IHM rows are bad, nothing imported:";
    for (size_t k = 0; k < doc->errors.size() && k < 10; ++k) {
      const ingest::IhmRowError& e = doc->errors[k];
      msg += (k ? "; " : " ") + std::string("row ") + std::to_string(e.row) +
             (e.column.empty() ? "" : " (" + e.column + ")") + ": " + e.message;
    }
    if (doc->errors.size() > 10) msg += "; ...";
    return InvalidArgument(msg + ". Fix them, or import with skip-bad-rows");
  }
  if (doc->items.empty()) return InvalidArgument("the IHM has no good rows; nothing imported");
  storage::IhmDocumentRecord rec;
  rec.name = name.empty() ? "IHM" : name;
  rec.format = format;
  rec.sha256 = ingest::Sha256Hex(content);
  rec.rows = doc->rows;
  rec.imported_by = by;
  HAZMAP_ASSIGN_OR_RETURN(int64_t id, catalog_.AddIhmDocument(ship, rec, doc->items));
  out.document_id = id;
  out.imported = doc->items.size();
  Result<ihm::ShipDefinition> defined = GetShip(ship);
  for (const ihm::IhmItem& item : doc->items)
    out.unresolved +=
        !defined.ok() ||
        !ihm::ResolveLocation(item.location, defined->frame, defined->compartments).place;
  return out;
}

Result<std::vector<storage::RegistrationRecord>> Hazards::Registrations(const std::string& ship) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::SessionRecord> sessions,
                          catalog_.ListSessions(ship));
  std::vector<storage::RegistrationRecord> out;
  for (const storage::SessionRecord& s : sessions) {
    HAZMAP_ASSIGN_OR_RETURN(std::optional<storage::RegistrationRecord> r,
                            catalog_.GetRegistration(s.id));
    if (r) out.push_back(*r);
  }
  return out;
}

Result<std::vector<ihm::Observation>> Hazards::Observations(
    const ihm::ShipDefinition& ship, const std::vector<storage::RegistrationRecord>& regs) {
  std::vector<ihm::Observation> out;
  for (const storage::RegistrationRecord& reg : regs) {
    Result<std::vector<storage::InstanceRecord>> instances =
        catalog_.ListLabelInstances(reg.session_id, 0);
    if (!instances.ok()) return instances.status();
    for (const storage::InstanceRecord& r : *instances) {
      if (!ihm::IsSuspectClass(r.class_name)) continue;
      ihm::Observation o;
      o.kind = ihm::ObservationKind::kInstance;
      o.session_id = reg.session_id;
      o.instance = r.instance.id;
      o.class_name = r.class_name;
      o.points = r.instance.points;
      o.confidence = r.instance.mean_confidence;
      o.position_ship_m = reg.T_ship_map * r.instance.centroid_m;
      o.bounds_ship_m = ihm::TransformBox(reg.T_ship_map, r.instance.bounds_m);
      out.push_back(std::move(o));
    }
    HAZMAP_ASSIGN_OR_RETURN(std::vector<gas::GasHotspot> hotspots,
                            catalog_.ListGasHotspots(reg.session_id, ""));
    std::map<std::string, uint32_t> rank;
    for (const gas::GasHotspot& h : hotspots) {
      ihm::Observation o;
      o.kind = ihm::ObservationKind::kHotspot;
      o.session_id = reg.session_id;
      o.species = h.species;
      o.rank = rank[h.species]++;
      o.peak_value = h.peak_value;
      o.confidence = float(h.confidence);
      o.position_ship_m = reg.T_ship_map * h.source_m;
      o.bounds_ship_m = ihm::TransformBox(reg.T_ship_map, {h.lo_m, h.hi_m});
      out.push_back(std::move(o));
    }
  }
  for (ihm::Observation& o : out) {
    o.compartment = ihm::AssignCompartment(o.position_ship_m, ship.compartments, 0.3);
    o.where = ihm::DescribeLocation(o.position_ship_m, ship.frame, ship.compartments);
  }
  return out;
}

namespace {

bool SameTarget(const storage::IhmLinkRecord& l, const ihm::Observation& o) {
  return l.kind == ihm::ObservationKindName(o.kind) && l.session_id == o.session_id &&
         l.target == o.target() && (o.is_instance() || l.species == o.species);
}

}  // namespace

Result<std::vector<ItemAnswer>> Hazards::Items(const ihm::ShipDefinition& ship,
                                               const std::vector<ihm::Observation>& observations) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ihm::IhmItem> items, catalog_.ListIhmItems(ship.name));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::IhmLinkRecord> links, catalog_.ListLinks(ship.name));
  std::map<int64_t, std::vector<storage::IhmLinkRecord>> by_item;
  for (const storage::IhmLinkRecord& l : links) by_item[l.item_id].push_back(l);
  std::vector<ItemAnswer> out;
  for (ihm::IhmItem& item : items) {
    ItemAnswer a;
    a.location = ihm::ResolveLocation(item.location, ship.frame, ship.compartments);
    a.links = by_item[item.id];
    for (const storage::IhmLinkRecord& l : a.links) {
      if (l.state != storage::LinkState::kActive) continue;
      if (l.kind == "compartment") {
        for (size_t c = 0; c < ship.compartments.size(); ++c)
          if (ship.compartments[c].id == l.target) {
            ihm::ShipPlace p;
            p.xy_m = ship.compartments[c].xy_m;
            p.lo_m.z() = ship.compartments[c].z_lo_m;
            p.hi_m.z() = ship.compartments[c].z_hi_m;
            a.location.place = p;
            a.location.parsed.compartment = int(c);
            a.location.precision = "compartment";
            a.location.reason = "placed by hand (" + l.linked_by + ")";
          }
      } else if (l.kind == "region") {
        ihm::ShipPlace p;
        p.lo_m = l.region_ship_m.min_m;
        p.hi_m = l.region_ship_m.max_m;
        a.location.place = p;
        a.location.parsed.compartment = -1;
        a.location.precision = "region";
        a.location.reason = "placed by hand (" + l.linked_by + ")";
      } else {
        for (const ihm::Observation& o : observations)
          if (SameTarget(l, o)) a.evidence.push_back(o);
      }
    }
    a.item = std::move(item);
    out.push_back(std::move(a));
  }
  return out;
}

Result<uint64_t> Hazards::LinkByRules(const std::string& ship_name, const std::string& by) {
  HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition ship, GetShip(ship_name));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::RegistrationRecord> regs, Registrations(ship_name));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ihm::Observation> obs, Observations(ship, regs));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ItemAnswer> items, Items(ship, obs));
  uint64_t added = 0;
  for (const ItemAnswer& a : items) {
    const ihm::HazardMaterial* m = ihm::MaterialByKey(a.item.material);
    if (m == nullptr || !a.location.place || a.item.status == "removed") continue;
    for (const ihm::Observation& o : obs) {
      if (!ihm::RuleMatches(*m, a.location, o, options_.link_rules)) continue;
      storage::IhmLinkRecord l;
      l.item_id = a.item.id;
      l.kind = ihm::ObservationKindName(o.kind);
      l.session_id = o.session_id;
      l.target = o.target();
      l.species = o.species;
      l.method = "rule";
      l.rule = ihm::RuleName(*m, o);
      l.linked_by = by;
      HAZMAP_ASSIGN_OR_RETURN(int64_t id, catalog_.PutLink(l, /*keep_existing=*/true));
      if (id != 0) ++added;
    }
  }
  return added;
}

Result<int64_t> Hazards::LinkItem(const std::string& ship_name, storage::IhmLinkRecord link) {
  HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition ship, GetShip(ship_name));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ihm::IhmItem> items, catalog_.ListIhmItems(ship_name));
  if (std::none_of(items.begin(), items.end(),
                   [&](const ihm::IhmItem& i) { return i.id == link.item_id; }))
    return NotFound("ship '" + ship_name + "' has no IHM item " + std::to_string(link.item_id));
  if (link.kind == "instance" || link.kind == "hotspot") {
    HAZMAP_ASSIGN_OR_RETURN(storage::SessionRecord s, catalog_.GetSession(link.session_id));
    if (s.ship != ship_name)
      return InvalidArgument("session " + link.session_id + " is of ship '" + s.ship + "'");
    if (link.kind == "instance") {
      Result<std::vector<storage::InstanceRecord>> inst =
          catalog_.ListLabelInstances(link.session_id, 0);
      if (!inst.ok()) return inst.status();
      if (std::none_of(inst->begin(), inst->end(), [&](const storage::InstanceRecord& r) {
            return int64_t(r.instance.id) == link.target;
          }))
        return NotFound("session " + link.session_id + " has no label instance " +
                        std::to_string(link.target));
    } else {
      HAZMAP_ASSIGN_OR_RETURN(std::vector<gas::GasHotspot> h,
                              catalog_.ListGasHotspots(link.session_id, link.species));
      if (link.target < 0 || link.target >= int64_t(h.size()))
        return NotFound("session " + link.session_id + " has no " + link.species + " hotspot " +
                        std::to_string(link.target));
    }
  } else if (link.kind == "compartment") {
    if (std::none_of(ship.compartments.begin(), ship.compartments.end(),
                     [&](const ihm::ShipCompartment& c) { return c.id == link.target; }))
      return NotFound("ship '" + ship_name + "' has no compartment " + std::to_string(link.target));
    link.session_id.clear();
  } else if (link.kind == "region") {
    if (!link.region_ship_m.min_m.allFinite() || !link.region_ship_m.max_m.allFinite() ||
        (link.region_ship_m.max_m.array() <= link.region_ship_m.min_m.array()).any())
      return InvalidArgument("the region's min must be below its max on every axis");
    link.session_id.clear();
  } else {
    return InvalidArgument("a link is to an instance, hotspot, compartment or region");
  }
  link.method = "hand";
  link.state = storage::LinkState::kActive;
  return catalog_.PutLink(link, /*keep_existing=*/false);
}

Status Hazards::SetLinkState(int64_t link_id, storage::LinkState state, const std::string& by,
                             const std::string& note) {
  return catalog_.SetLinkState(link_id, state, by, note);
}

Result<HazardAnswer> Hazards::QueryHazards(const HazardQuery& q) {
  HazardAnswer out;
  HAZMAP_ASSIGN_OR_RETURN(ihm::ShipDefinition ship, GetShip(q.ship));
  out.ship = ship;
  const ihm::ShipFrame& frame = out.ship.frame;
  // The query's place.
  ihm::ShipPlace place;
  int q_compartment = -1, q_deck = -1;
  if (!q.deck.empty()) {
    q_deck = frame.FindDeck(q.deck);
    if (q_deck < 0) return NotFound("ship '" + q.ship + "' has no deck '" + q.deck + "'");
    std::tie(place.lo_m.z(), place.hi_m.z()) = frame.DeckBand(q_deck);
  }
  if (!q.compartment.empty()) {
    const ihm::ResolvedLocation r = ihm::ResolveLocation(
        q.compartment + (q.deck.empty() ? "" : ", " + q.deck), frame, out.ship.compartments);
    if (r.parsed.compartment < 0 || !r.place)
      return NotFound("compartment '" + q.compartment +
                      "': " + (r.reason.empty() ? "not in the ship's compartments" : r.reason));
    q_compartment = r.parsed.compartment;
    place.xy_m = r.place->xy_m;
    place.lo_m.z() = std::max(place.lo_m.z(), r.place->lo_m.z());
    place.hi_m.z() = std::min(place.hi_m.z(), r.place->hi_m.z());
  }
  if (q.frame_lo || q.frame_hi) {
    if (!q.frame_lo || !q.frame_hi || *q.frame_hi < *q.frame_lo)
      return InvalidArgument("a frame range needs both ends, low to high");
    place.lo_m.x() = frame.FrameX(*q.frame_lo);
    place.hi_m.x() = frame.FrameX(*q.frame_hi);
  }
  if (q.region_ship_m) {
    place.lo_m = place.lo_m.cwiseMax(q.region_ship_m->min_m);
    place.hi_m = place.hi_m.cwiseMin(q.region_ship_m->max_m);
  }
  const bool placed = q_deck >= 0 || q_compartment >= 0 || q.frame_lo || q.region_ship_m;
  std::vector<std::string> materials;
  for (const std::string& m : q.materials) {
    const ihm::HazardMaterial* hm = ihm::FindMaterial(m);
    if (hm == nullptr) return NotFound("'" + m + "' is not a hazardous material hazmap knows");
    materials.push_back(hm->key);
  }
  std::vector<std::string> classes;
  for (const std::string& c : q.classes) classes.push_back(Lower(c));

  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::RegistrationRecord> regs, Registrations(q.ship));
  out.registrations = regs;
  HAZMAP_ASSIGN_OR_RETURN(std::vector<storage::IhmDocumentRecord> docs,
                          catalog_.ListIhmDocuments(q.ship));
  out.documents = docs;
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ihm::Observation> obs, Observations(out.ship, regs));
  HAZMAP_ASSIGN_OR_RETURN(std::vector<ItemAnswer> items, Items(out.ship, obs));

  auto obs_in_place = [&](const ihm::Observation& o) {
    if (q_compartment >= 0 && o.compartment != q_compartment) return false;
    return place.Contains(o.position_ship_m, 0);
  };
  std::set<std::tuple<std::string, std::string, std::string, int64_t>> linked;
  for (const ItemAnswer& a : items)
    for (const storage::IhmLinkRecord& l : a.links)
      if (l.state == storage::LinkState::kActive)
        linked.insert({l.kind, l.session_id, l.species, l.target});

  for (ItemAnswer& a : items) {
    const ihm::HazardMaterial* m = ihm::MaterialByKey(a.item.material);
    if (!materials.empty() &&
        std::find(materials.begin(), materials.end(), a.item.material) == materials.end())
      continue;
    if (!classes.empty()) {
      bool any = false;
      for (const std::string& c : classes)
        any |= m != nullptr && std::find(m->suspect_classes.begin(), m->suspect_classes.end(), c) !=
                                   m->suspect_classes.end();
      if (!any) continue;
    }
    if (!a.location.place) {
      if (!q.include_unresolved) continue;
    } else if (placed) {
      // The item's place meets the query's: same compartment when one is asked,
      // overlapping limits otherwise.
      if (q_compartment >= 0 && a.location.parsed.compartment >= 0 &&
          a.location.parsed.compartment != q_compartment)
        continue;
      const AxisAlignedBox ib = a.location.place->Bounds(), qb = place.Bounds();
      if (!Overlaps(ib, qb)) continue;
      if (q_compartment >= 0 && a.location.parsed.compartment < 0) {
        // A deck-and-frames item: meets the compartment when its box does.
        ihm::ShipPlace cp;
        cp.xy_m = place.xy_m;
        if (!Overlaps(ib, cp.Bounds())) continue;
      }
    }
    // Images of the evidence, and whether the place was scanned at all.
    for (ihm::Observation& o : a.evidence)
      if (o.is_instance()) {
        Result<std::vector<fusion::ImageEvidence>> imgs =
            catalog_.ListInstanceEvidence(o.session_id, o.instance);
        if (imgs.ok())
          o.images.assign(imgs->begin(), imgs->begin() + std::min<size_t>(3, imgs->size()));
      }
    if (a.location.place && a.evidence.empty()) {
      const AxisAlignedBox b = a.location.place->Bounds();
      for (const storage::RegistrationRecord& reg : regs) {
        if (!b.min_m.allFinite() || !b.max_m.allFinite()) {
          a.scanned = true;
          break;
        }
        OrientedBox ob;
        const Eigen::Isometry3d T_map_ship = reg.T_ship_map.inverse();
        ob.center_m = T_map_ship * (0.5 * (b.min_m + b.max_m));
        ob.half_extents_m = 0.5 * (b.max_m - b.min_m);
        ob.rotation = Eigen::Quaterniond(T_map_ship.linear());
        Result<Region> region = Region::FromOriented(ob);
        if (!region.ok()) continue;
        Result<PointsQuery> pts = maps_.PreparePointsQuery(reg.session_id, *region, 1);
        if (pts.ok() && pts->total_points >= options_.min_scanned_points) {
          a.scanned = true;
          break;
        }
      }
    } else if (!a.evidence.empty()) {
      a.scanned = true;
    }
    out.items.push_back(std::move(a));
  }
  // Seen, but no item links it.
  const std::vector<std::string>& sightings = ihm::HazardSightingClasses();
  for (const ihm::Observation& o : obs) {
    if (linked.count({ihm::ObservationKindName(o.kind), o.session_id, o.species, o.target()}))
      continue;
    if (o.is_instance() &&
        (std::find(sightings.begin(), sightings.end(), o.class_name) == sightings.end() ||
         o.points < options_.min_unlisted_points))
      continue;
    if (!classes.empty() &&
        std::find(classes.begin(), classes.end(), o.class_name) == classes.end())
      continue;
    if (placed && !obs_in_place(o)) continue;
    ihm::Observation u = o;
    if (u.is_instance()) {
      Result<std::vector<fusion::ImageEvidence>> imgs =
          catalog_.ListInstanceEvidence(u.session_id, u.instance);
      if (imgs.ok())
        u.images.assign(imgs->begin(), imgs->begin() + std::min<size_t>(3, imgs->size()));
    }
    out.unlisted.push_back(std::move(u));
  }
  return out;
}

}  // namespace hazmap::server
