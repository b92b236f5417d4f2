// The states a job, a session and an IHM link go through. The catalog stores
// and the API sends them by name; the code compares the enums.
#pragma once

#include <optional>
#include <string_view>

namespace hazmap::storage {

enum class JobState { kQueued, kRunning, kSucceeded, kFailed, kCancelled };
enum class SessionState { kProcessing, kReady, kFailed };
// A rejected link is one a person said is wrong: the rules never make it again.
enum class LinkState { kActive, kRejected };

// "queued", "running", ...: the names the catalog's schema allows.
const char* StateName(JobState state);
const char* StateName(SessionState state);
const char* StateName(LinkState state);
std::optional<JobState> ParseJobState(std::string_view name);
std::optional<SessionState> ParseSessionState(std::string_view name);
std::optional<LinkState> ParseLinkState(std::string_view name);

// Succeeded, failed or cancelled: the job will not change again.
inline bool IsTerminal(JobState s) {
  return s == JobState::kSucceeded || s == JobState::kFailed || s == JobState::kCancelled;
}

}  // namespace hazmap::storage
