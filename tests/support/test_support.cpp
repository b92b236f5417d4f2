#include "tests/support/test_support.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "ingest/importers.h"
#include "ingest/session.h"

namespace hazmap::test {

TempDir::TempDir() {
  std::random_device rd;
  path_ =
      fs::temp_directory_path() / ("hazmap-test-" + std::to_string(rd()) + std::to_string(rd()));
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

ServerProcess::ServerProcess(const fs::path& data_dir, std::vector<std::string> args)
    : data_dir_(data_dir), args_(std::move(args)) {
  port_file_ = data_dir_.parent_path() / (data_dir_.filename().string() + ".port");
  log_ = data_dir_.parent_path() / (data_dir_.filename().string() + ".log");
}

ServerProcess::~ServerProcess() {
  if (pid_ > 0) Stop();
}

bool ServerProcess::Start() {
  std::error_code ec;
  fs::remove(port_file_, ec);
  std::vector<std::string> argv = {HAZMAPD_PATH,  "--data-dir",  data_dir_.string(), "--listen",
                                   "127.0.0.1:0", "--port-file", port_file_.string()};
  argv.insert(argv.end(), args_.begin(), args_.end());
  pid_ = fork();
  if (pid_ == 0) {
    FILE* log = std::fopen(log_.c_str(), "a");
    if (log) {
      dup2(fileno(log), 1);
      dup2(fileno(log), 2);
    }
    std::vector<char*> cargv;
    for (auto& a : argv) cargv.push_back(a.data());
    cargv.push_back(nullptr);
    execv(cargv[0], cargv.data());
    _exit(127);
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return false;
    }
    std::ifstream in(port_file_);
    if (in >> port_ && port_ > 0) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

int ServerProcess::Stop() {
  if (pid_ <= 0) return -1;
  kill(pid_, SIGTERM);
  int status = 0;
  waitpid(pid_, &status, 0);
  pid_ = -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

void ServerProcess::Kill() {
  if (pid_ <= 0) return;
  kill(pid_, SIGKILL);
  int status = 0;
  waitpid(pid_, &status, 0);
  pid_ = -1;
}

int RunCommand(const std::string& command, std::string* out) {
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return -1;
  std::array<char, 4096> buf{};
  std::string text;
  size_t n = 0;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) text.append(buf.data(), n);
  const int status = pclose(pipe);
  if (out) *out = text;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteFile(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

void MakeSampleSession(const fs::path& dir, int frames) {
  ingest::SampleSessionOptions o;
  o.frames = static_cast<uint32_t>(frames);
  if (!ingest::WriteSampleSession(dir, o).ok()) throw std::runtime_error("sample session");
}

void ResealSession(const fs::path& dir) {
  ingest::SessionManifest m;
  m.ship = "sample-ship";
  m.session = "resealed";
  if (!ingest::WriteSessionJson(dir, m).ok()) throw std::runtime_error("reseal");
}

}  // namespace hazmap::test
