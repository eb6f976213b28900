#include "lammps_run/script_checkpoint.hpp"

#include <nlohmann/json.hpp>
#include <system_error>

#include "core/state_file.hpp"
#include "kdem/durable.hpp"
#include "kdem/errors.hpp"
#include "kdem/h5.hpp"

namespace fs = std::filesystem;

namespace kdem::lammps {

namespace {

constexpr const char* kKind = "kdem lammps checkpoint";  // the file's /kind
constexpr std::int64_t kFormat = 1;

std::uint32_t text_crc(const fs::path& file) {
  std::error_code ec;
  const auto size = fs::file_size(file, ec);
  if (ec) throw InputError(file.string() + ": cannot read the script: " + ec.message());
  return file_crc32(file.string(), 0, size);
}

// A file under the output folder by its name there (the folder may be moved or
// copied, and resumed where it lies), any other by its absolute path.
std::string name_in(const fs::path& out_dir, const std::string& file) {
  const std::string dir = fs::absolute(out_dir).lexically_normal().string() + "/";
  return file.rfind(dir, 0) == 0 ? "./" + file.substr(dir.size()) : file;
}

std::string path_of(const fs::path& out_dir, const std::string& name) {
  return name.rfind("./", 0) == 0 ? (fs::absolute(out_dir) / name.substr(2)).lexically_normal().string()
                                  : name;
}

nlohmann::json journal_json(const ScriptJournal& jr, const fs::path& out_dir) {
  nlohmann::json runs = nlohmann::json::array();
  for (const auto& r : jr.runs)
    runs.push_back({{"where", r.where}, {"start", r.start}, {"end", r.end}, {"atoms", r.atoms}});
  std::map<std::string, std::int64_t> lengths;
  for (const auto& [file, length] : jr.file_lengths) lengths[name_in(out_dir, file)] = length;
  std::vector<std::string> present;
  for (const std::string& file : jr.files_present) present.push_back(name_in(out_dir, file));
  return {
      {"runs", runs}, {"file_lengths", lengths}, {"files_present", present}, {"last_dumps", jr.last_dumps}};
}

ScriptJournal journal_from(const nlohmann::json& j, const fs::path& out_dir) {
  ScriptJournal jr;
  for (const auto& r : j.at("runs"))
    jr.runs.push_back({r.at("where").get<std::string>(), r.at("start").get<std::int64_t>(),
                       r.at("end").get<std::int64_t>(), r.value("atoms", std::int64_t{0})});
  for (const auto& [name, length] : j.at("file_lengths").get<std::map<std::string, std::int64_t>>())
    jr.file_lengths[path_of(out_dir, name)] = length;
  for (const std::string& name : j.at("files_present").get<std::vector<std::string>>())
    jr.files_present.push_back(path_of(out_dir, name));
  jr.last_dumps = j.at("last_dumps").get<std::map<std::string, std::int64_t>>();
  return jr;
}

}  // namespace

nlohmann::json script_options_json(const ScriptOptions& o) {
  nlohmann::json vars = nlohmann::json::array();
  for (const auto& [name, values] : o.variables) vars.push_back({{"name", name}, {"values", values}});
  return {{"variables", vars},
          {"out_dir", o.out_dir},
          {"log_file", o.log_file},
          {"echo", o.echo},
          {"checkpoint_every", o.checkpoint_every},
          {"progress_every", o.progress_every},
          {"partitions", o.partitions},
          {"partition", o.partition}};
}

ScriptOptions script_options_from(const nlohmann::json& j) {
  ScriptOptions o;
  for (const auto& v : j.at("variables"))
    o.variables.emplace_back(v.at("name").get<std::string>(), v.at("values").get<std::vector<std::string>>());
  o.out_dir = j.at("out_dir").get<std::string>();
  o.log_file = j.at("log_file").get<std::string>();
  o.echo = j.at("echo").get<std::string>();
  o.checkpoint_every = j.at("checkpoint_every").get<std::int64_t>();
  o.progress_every = j.at("progress_every").get<std::int64_t>();
  o.partitions = j.value("partitions", 1);  // checkpoints before -partition have one
  o.partition = j.value("partition", 0);
  return o;
}

std::vector<std::string> files_under(const fs::path& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec))
    if (it->is_regular_file()) files.push_back(fs::absolute(it->path()).string());
  return files;
}

void write_script_checkpoint(const fs::path& out_dir, const ScriptCheckpoint& c) {
  const nlohmann::json record = {{"script", c.script.string()},
                                 {"folder", c.folder.string()},
                                 {"script_crc", c.script_crc},
                                 {"options", script_options_json(c.options)},
                                 {"journal", journal_json(c.journal, out_dir)}};
  const fs::path next = out_dir / "checkpoint.new.h5";
  h5::write_sealed(
      next.string(),
      [&](h5::File& f) {
        f.attr("/", "kind", std::string(kKind));
        f.attr("/", "format", kFormat);
        f.attr("/", "record", record.dump());
        f.write("/thermo_values", c.journal.thermo_values);
        write_engine_state(f, c.state);
      },
      /*sync_folder=*/false);
  rename_file(next.string(), (out_dir / "checkpoint.h5").string());
}

ScriptCheckpoint read_script_checkpoint(const fs::path& out_dir) {
  const fs::path file = out_dir / "checkpoint.h5";
  if (!fs::exists(file))
    throw InputError(file.string() +
                     ": no checkpoint there (kdem lammps writes one with --checkpoint-every N, "
                     "and when SIGINT or SIGTERM stops it)");
  ScriptCheckpoint c;
  try {
    h5::File f(file.string(), h5::File::Mode::ReadSealed);
    if (f.attr_string("/", "kind") != kKind)
      throw std::runtime_error("it is not a LAMMPS script's checkpoint");
    if (f.attr_int("/", "format") != kFormat)
      throw std::runtime_error("its format " + std::to_string(f.attr_int("/", "format")) +
                               " is not this kdem's (" + std::to_string(kFormat) + ")");
    const nlohmann::json record = nlohmann::json::parse(f.attr_string("/", "record"));
    c.script = record.at("script").get<std::string>();
    c.folder = record.at("folder").get<std::string>();
    c.script_crc = record.at("script_crc").get<std::uint32_t>();
    c.options = script_options_from(record.at("options"));
    c.journal = journal_from(record.at("journal"), out_dir);
    c.options.out_dir = fs::absolute(out_dir).lexically_normal().string();  // where it lies now
    c.journal.thermo_values = f.read_double("/thermo_values");
    c.state = read_engine_state(f);
  } catch (const std::exception& e) {
    throw InputError(file.string() + ": cannot resume from it: " + e.what());
  }
  if (c.journal.runs.empty()) throw InputError(file.string() + ": cannot resume from it: it records no run");
  if (text_crc(c.folder / c.script) != c.script_crc)
    throw InputError((c.folder / c.script).string() + ": the script is not the one the checkpoint in " +
                     out_dir.string() +
                     " ran (its text changed); run it again from the start, without --resume");
  return c;
}

std::uint32_t script_crc(const fs::path& script) { return text_crc(script); }

}  // namespace kdem::lammps
