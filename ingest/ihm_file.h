// The files a ship's hazardous-materials expert brings: the IHM as CSV or JSON
// (one row per item, the columns of the IMO guidelines' tables) and the ship's
// definition (frame spacing, decks, compartments from the general arrangement).
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "processing/core/status.h"
#include "processing/ihm/ihm_item.h"
#include "processing/ihm/ship_frame.h"

namespace hazmap::ingest {

struct IhmRowError {
  size_t row = 0;
  std::string column;  // "" when the whole row is wrong
  std::string message;
};

struct IhmDocument {
  std::vector<ihm::IhmItem> items;  // the good rows
  std::vector<IhmRowError> errors;
  size_t rows = 0;  // data rows read
};

// INVALID_ARGUMENT for a file that is not an IHM at all (no header, required
// columns missing, not JSON); bad rows are listed in IhmDocument::errors.
// Required: location, material, and a name. Known headers (case and
// punctuation ignored): No., Part, Name of equipment and machinery / Application
// of paint / Name of structural element / Name / Description, Location,
// Materials, Parts where used, Approximate quantity, Unit, Status, Source
// document, Page, Remarks.
Result<IhmDocument> ParseIhmCsv(std::string_view text);
// {"items": [{"part", "number", "name", "location", "material", "parts_where_used",
//   "quantity", "unit", "status", "source_document", "source_page", "remarks"}]}
Result<IhmDocument> ParseIhmJson(std::string_view text);

// ship.json: {"ship", "frame0_x_m", "frame_spacing": [{"from_frame", "spacing_m"}],
//  "decks": [{"name", "aliases", "z_m"}], "top_deck_height_m",
//  "compartments": [{"name", "deck", "outline_m": [[x, y], ...], "z_m": [lo, hi]}],
//  "reference_points": [{"name", "ship_m": [x, y, z]}]}. Errors name the entry.
Result<ihm::ShipDefinition> ParseShipDefinition(std::string_view json_text);
std::string ShipDefinitionJson(const ihm::ShipDefinition& ship);

}  // namespace hazmap::ingest
