// What a study directory already holds (src/study/status.hpp).
#include "study/status.hpp"

#include <sys/stat.h>

#include <cstdio>
#include <nlohmann/json.hpp>
#include <vector>

#include "kdem/h5.hpp"
#include "kdem/hopper.hpp"
#include "kdem/io.hpp"
#include "study/study_names.hpp"

namespace fs = std::filesystem;

namespace kdem::detail {

namespace {

nlohmann::json read_json(const fs::path& file) {
  return nlohmann::json::parse(read_text_file(file.string()));
}

// summary.json there, and run.h5 as recorded (same size and time: not read
// again) or else sealed and sound (read whole).
bool outputs_sound(const fs::path& dir, const nlohmann::json& record) {
  if (!fs::exists(dir / "summary.json")) return false;
  const fs::path run = dir / "run.h5";
  const nlohmann::json stamp = output_stamp(run);
  if (!stamp.is_null() && record.contains("run_h5") && record["run_h5"] == stamp) return true;
  return h5::check_seal(run.string()).ok;
}

// The study sets output.dir and hopper.pile to folders of its own: two records
// of one replica agree when everything else does (the folders' names follow
// from the settings, which the other overrides hold).
bool same_but_study_paths(const nlohmann::json& recorded, const std::vector<std::string>& now) {
  auto strip = [](std::vector<std::string> v) {
    std::vector<std::string> out;
    for (const std::string& o : v)
      if (o.rfind("output.dir=", 0) != 0 && o.rfind("hopper.pile=", 0) != 0) out.push_back(o);
    return out;
  };
  return strip(recorded.get<std::vector<std::string>>()) == strip(now);
}

// The indexed folder under `parent` that holds `name` ("" when none, or more
// than one: then neither is taken).
fs::path indexed_folder(const fs::path& parent, const std::string& name, char prefix) {
  fs::path found;
  int count = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(parent, ec)) {
    if (!e.is_directory(ec) || unindexed_name(e.path().filename().string(), prefix) != name) continue;
    found = e.path();
    ++count;
  }
  return count == 1 ? found : fs::path();
}

// A replica's record in `dir` that is done for the same scene (but the study's
// paths) with sound outputs.
bool done_elsewhere(const fs::path& dir, const StudyReplica& rep) {
  try {
    const nlohmann::json j = read_json(dir / "replica.json");
    return j.at("status") == "done" && same_but_study_paths(j.at("overrides"), rep.overrides) &&
           j.value("base_text", std::string()) == rep.scene.text && outputs_sound(dir, j);
  } catch (const std::exception&) {
    return false;
  }
}

bool adopt_replica(const StudyReplica& rep, const fs::path& from) {
  const fs::path to = rep.scene.output.dir;
  const bool done = done_elsewhere(from, rep);
  std::error_code ec;
  fs::rename(from, to, ec);
  if (ec) {
    std::fprintf(stderr, "[study] %s not adopted as %s: %s\n", from.c_str(), to.c_str(),
                 ec.message().c_str());
    return false;
  }
  if (done) {
    nlohmann::json j = read_json(to / "replica.json");
    j["name"] = rep.name;
    j["index"] = rep.index;
    j["overrides"] = rep.overrides;
    write_file_atomic((to / "replica.json").string(), j.dump(2) + "\n");
  } else {
    remove_checkpoints(to.string());
  }
  return true;
}

}  // namespace

nlohmann::json output_stamp(const fs::path& file) {
  struct stat sb {};
  if (::stat(file.c_str(), &sb) != 0) return nullptr;
  const long long ns = static_cast<long long>(sb.st_mtim.tv_sec) * 1000000000LL + sb.st_mtim.tv_nsec;
  return {{"bytes", static_cast<long long>(sb.st_size)}, {"mtime_ns", ns}};  // as Python's os.stat
}

bool replica_finished(const StudyReplica& rep) { return recorded_status(rep) == "done"; }

std::string recorded_status(const StudyReplica& rep) {
  const fs::path dir = rep.scene.output.dir;
  try {
    if (!fs::exists(dir / "replica.json")) return "";
    const nlohmann::json j = read_json(dir / "replica.json");  // read once for both questions
    // A study folder moved or copied whole keeps its records: their paths name
    // where it was, the folder's place now names the replica.
    if (!same_but_study_paths(j.at("overrides"), rep.overrides) ||
        j.value("base_text", std::string()) != rep.scene.text)
      return "";
    const std::string status = j.at("status").get<std::string>();
    if (status == "done") return outputs_sound(dir, j) ? "done" : "";
    return status;
  } catch (const std::exception&) {
    return "";
  }
}

bool pile_recorded_done(const StudyPile& pile) {
  const fs::path dir = pile.scene.output.dir;
  try {
    if (!fs::exists(dir / "pile.json")) return false;
    const nlohmann::json j = read_json(dir / "pile.json");
    return j.at("status") == "done" && fs::exists(dir / "settled.h5");
  } catch (const std::exception&) {
    return false;
  }
}

std::string pile_problem(const StudyPile& pile) {
  const fs::path dir = pile.scene.output.dir, settled = dir / "settled.h5";
  bool sealed_before = false;  // settled.h5 as pile.json recorded it after checking its seal
  try {
    const nlohmann::json stamp = output_stamp(settled);
    const nlohmann::json j = read_json(dir / "pile.json");
    sealed_before = !stamp.is_null() && j.contains("settled_h5") && j["settled_h5"] == stamp;
  } catch (const std::exception&) {
  }
  return pile_mismatch(pile.scene, settled.string(), sealed_before);
}

bool pile_finished(const StudyPile& pile) { return pile_recorded_done(pile) && pile_problem(pile).empty(); }

int adopt_indexed_folders(const Study& st, const std::vector<char>& in_scope) {
  int adopted = 0;
  const fs::path out = st.out_dir;
  std::vector<char> pile_in(st.piles.size(), 0);
  for (const StudyReplica& rep : st.replicas)
    if (rep.pile >= 0 && in_scope[static_cast<std::size_t>(rep.index)])
      pile_in[static_cast<std::size_t>(rep.pile)] = 1;
  for (std::size_t k = 0; k < st.piles.size(); ++k) {
    const StudyPile& pile = st.piles[k];
    const fs::path to = pile.scene.output.dir;
    if (!pile_in[k]) continue;
    if (fs::exists(to)) continue;
    const fs::path from = indexed_folder(out / "piles", pile.name, 'p');
    if (from.empty()) continue;
    std::error_code ec;
    fs::rename(from, to, ec);  // a pile's checkpoint takes the folder it is in (scene_from_checkpoint)
    if (!ec) ++adopted;
  }
  for (const StudyReplica& rep : st.replicas) {
    if (!in_scope[static_cast<std::size_t>(rep.index)] || fs::exists(rep.scene.output.dir)) continue;
    const fs::path from = indexed_folder(out / "replicas", rep.name, 'r');
    if (!from.empty() && adopt_replica(rep, from)) ++adopted;
  }
  if (adopted > 0)
    std::fprintf(stderr, "[study] adopted %d folder(s) named by index (r0000_..., p0000_...) under %s\n",
                 adopted, st.out_dir.c_str());
  return adopted;
}

bool replica_done_or_adoptable(const Study& st, const StudyReplica& rep) {
  if (fs::exists(rep.scene.output.dir)) return replica_finished(rep);
  const fs::path from = indexed_folder(fs::path(st.out_dir) / "replicas", rep.name, 'r');
  return !from.empty() && done_elsewhere(from, rep);
}

bool pile_done_or_adoptable(const Study& st, const StudyPile& pile) {
  if (fs::exists(pile.scene.output.dir)) return pile_finished(pile);
  const fs::path from = indexed_folder(fs::path(st.out_dir) / "piles", pile.name, 'p');
  if (from.empty()) return false;
  try {
    const nlohmann::json j = read_json(from / "pile.json");
    return j.at("status") == "done" && pile_mismatch(pile.scene, (from / "settled.h5").string()).empty();
  } catch (const std::exception&) {
    return false;
  }
}

}  // namespace kdem::detail
