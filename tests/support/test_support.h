// Shared test utilities: temporary directories, a real hazmapd child process
// on 127.0.0.1 with port 0, and session builders.
#pragma once

#include <sys/types.h>

#include <filesystem>
#include <string>
#include <vector>

namespace hazmap::test {

namespace fs = std::filesystem;

// A fresh directory under the system temp dir, removed on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// hazmapd started as a child process; stopped (SIGTERM) on destruction.
class ServerProcess {
 public:
  // Starts with deploy/hazmapd.example.json; --data-dir, --listen 127.0.0.1:0 and
  // --port-file are added, then `args`.
  ServerProcess(const fs::path& data_dir, std::vector<std::string> args);
  ~ServerProcess();

  // Starts and waits until the port file appears; false on timeout/exit.
  bool Start();
  // SIGTERM and wait; returns the exit status.
  int Stop();
  void Kill();  // SIGKILL and wait
  bool running() const { return pid_ > 0; }
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  const fs::path& log_path() const { return log_; }

 private:
  fs::path data_dir_;
  std::vector<std::string> args_;
  fs::path port_file_;
  fs::path log_;
  pid_t pid_ = -1;
  int port_ = 0;
};

// Runs a command, returns its exit code and stdout.
int RunCommand(const std::string& command, std::string* out);

std::string ReadFile(const fs::path& path);
void WriteFile(const fs::path& path, const std::string& bytes);

// Writes the hand-made sample session (ingest::WriteSampleSession) at `dir`.
void MakeSampleSession(const fs::path& dir, int frames = 4);
// Rewrites session.json after a test changed files, so checksums match again.
void ResealSession(const fs::path& dir);

}  // namespace hazmap::test
