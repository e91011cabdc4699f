// Runs LLVMFuzzerTestOneInput once on every file named on the command line or found in a
// directory named there (not recursive): the corpus as a regression test in builds without
// libFuzzer. Exit 0 when every input ran; a crash or sanitizer report ends the process.
#include <dirent.h>
#include <sys/stat.h>

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);

namespace {

bool run_file(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    std::fprintf(stderr, "fuzz: cannot open %s\n", path.c_str());
    return false;
  }
  std::vector<std::uint8_t> data;
  std::uint8_t buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, f)) > 0;)
    data.insert(data.end(), buf, buf + n);
  std::fclose(f);
  LLVMFuzzerTestOneInput(data.data(), data.size());
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  int inputs = 0;
  bool ok = true;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    struct stat st {};
    if (stat(arg.c_str(), &st) != 0) {
      std::fprintf(stderr, "fuzz: %s: no such file or directory\n", arg.c_str());
      ok = false;
      continue;
    }
    if (!S_ISDIR(st.st_mode)) {
      ok = run_file(arg) && ok;
      ++inputs;
      continue;
    }
    DIR* dir = opendir(arg.c_str());
    if (dir == nullptr) {
      ok = false;
      continue;
    }
    std::vector<std::string> names;
    while (const dirent* e = readdir(dir)) {
      if (e->d_name[0] != '.') names.push_back(arg + "/" + e->d_name);
    }
    closedir(dir);
    for (const std::string& name : names) {
      ok = run_file(name) && ok;
      ++inputs;
    }
  }
  std::printf("fuzz: %d inputs ran\n", inputs);
  return ok && inputs > 0 ? 0 : 1;
}
