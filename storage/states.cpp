#include "storage/states.h"

#include <array>
#include <utility>

namespace hazmap::storage {
namespace {

constexpr std::array<std::pair<JobState, const char*>, 5> kJobStates{{
    {JobState::kQueued, "queued"},
    {JobState::kRunning, "running"},
    {JobState::kSucceeded, "succeeded"},
    {JobState::kFailed, "failed"},
    {JobState::kCancelled, "cancelled"},
}};
constexpr std::array<std::pair<SessionState, const char*>, 3> kSessionStates{{
    {SessionState::kProcessing, "processing"},
    {SessionState::kReady, "ready"},
    {SessionState::kFailed, "failed"},
}};
constexpr std::array<std::pair<LinkState, const char*>, 2> kLinkStates{{
    {LinkState::kActive, "active"},
    {LinkState::kRejected, "rejected"},
}};

template <typename E, size_t N>
const char* NameIn(const std::array<std::pair<E, const char*>, N>& table, E state) {
  for (const auto& [s, name] : table)
    if (s == state) return name;
  return "unknown";
}
template <typename E, size_t N>
std::optional<E> ParseIn(const std::array<std::pair<E, const char*>, N>& table,
                         std::string_view name) {
  for (const auto& [s, n] : table)
    if (name == n) return s;
  return std::nullopt;
}

}  // namespace

const char* StateName(JobState s) { return NameIn(kJobStates, s); }
const char* StateName(SessionState s) { return NameIn(kSessionStates, s); }
const char* StateName(LinkState s) { return NameIn(kLinkStates, s); }
std::optional<JobState> ParseJobState(std::string_view n) { return ParseIn(kJobStates, n); }
std::optional<SessionState> ParseSessionState(std::string_view n) {
  return ParseIn(kSessionStates, n);
}
std::optional<LinkState> ParseLinkState(std::string_view n) { return ParseIn(kLinkStates, n); }

}  // namespace hazmap::storage
