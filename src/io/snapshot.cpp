#include "kdem/snapshot.hpp"

#include <algorithm>
#include <cerrno>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include "kdem/durable.hpp"
#include "kdem/errors.hpp"
#include "kdem/h5.hpp"

namespace fs = std::filesystem;

namespace kdem {

std::string dump_frame_header(std::int64_t step, std::size_t atoms, const HostParticles& box,
                              const std::string& columns) {
  std::string text;
  char tmp[256];
  std::snprintf(tmp, sizeof tmp,
                "ITEM: TIMESTEP\n%lld\nITEM: NUMBER OF ATOMS\n%zu\nITEM: BOX BOUNDS ff ff ff\n",
                static_cast<long long>(step), atoms);
  text += tmp;
  for (int d = 0; d < 3; ++d) {
    std::snprintf(tmp, sizeof tmp, "%-1.16e %-1.16e\n", box.box_lo[d], box.box_hi[d]);
    text += tmp;
  }
  return text + "ITEM: ATOMS " + columns + "\n";
}

std::string format_dump_frame(std::int64_t step, const HostParticles& p) {
  std::vector<std::size_t> order(p.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
  std::string buf;
  buf.reserve(256 + p.size() * 220);
  char tmp[512];
  buf += dump_frame_header(step, p.size(), p, "id type x y z vx vy vz omegax omegay omegaz");
  for (std::size_t k : order) {
    std::snprintf(tmp, sizeof tmp, "%lld %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n",
                  static_cast<long long>(p.id[k]), p.type[k], p.x[k][0], p.x[k][1], p.x[k][2], p.v[k][0],
                  p.v[k][1], p.v[k][2], p.omega[k][0], p.omega[k][1], p.omega[k][2]);
    buf += tmp;
  }
  return buf;
}

ParticleSeries::ParticleSeries(fs::path out_dir, fs::path dump, bool snapshots_h5)
    : out_(std::move(out_dir)), dump_path_(std::move(dump)), snapshots_h5_(snapshots_h5) {}

void ParticleSeries::start() {
  record_ = SeriesRecord{};
  if (dump_path_.empty()) return;
  dump_.reset(std::fopen(dump_path_.c_str(), "wb"));
  if (!dump_) throw_output_error(dump_path_.string(), "creating the dump file", errno);
}

void ParticleSeries::resume(const SeriesRecord& record, std::int64_t step) {
  record_ = SeriesRecord{};
  snapshot_times_.clear();
  snapshot_particles_.clear();
  if (!dump_path_.empty()) resume_dump(record);
  if (snapshots_h5_) resume_snapshots(record, step);
}

void ParticleSeries::resume_dump(const SeriesRecord& record) {
  const std::string path = dump_path_.string();
  const auto bytes = static_cast<std::uintmax_t>(record.dump_bytes);
  const char* fix = ": restore it, or start the run again without --resume";
  std::error_code ec;
  const bool exists = fs::exists(dump_path_, ec);
  if (!exists && bytes > 0)
    throw InputError("the dump file '" + path + "' is gone (the checkpoint records " + std::to_string(bytes) +
                     " bytes of it)" + fix);
  if (exists) {
    const std::uintmax_t size = fs::file_size(dump_path_, ec);
    if (ec || size < bytes)
      throw InputError("the dump file '" + path + "' holds " + std::to_string(ec ? 0 : size) +
                       " bytes, fewer than the " + std::to_string(bytes) + " the checkpoint records" + fix);
    if (file_crc32(path, 0, bytes) != record.dump_crc)
      throw InputError("the dump file '" + path + "' changed after the checkpoint (its first " +
                       std::to_string(bytes) +
                       " bytes no longer match the CRC-32 the checkpoint records; "
                       "it is not this run's dump)" +
                       fix);
    fs::resize_file(dump_path_, bytes, ec);  // the frames after the checkpoint are written again
    if (ec) throw_output_error(path, "cutting the dump file back to the checkpoint", ec.value());
  }
  dump_.reset(std::fopen(dump_path_.c_str(), "ab"));
  if (!dump_) throw_output_error(path, "opening the dump file", errno);
  record_.dump_bytes = record.dump_bytes;
  record_.dump_crc = record.dump_crc;
}

namespace {
// The step of OUT/snapshots/step_<N>.h5 (-1 for any other name).
std::int64_t snapshot_step(const fs::path& f) {
  const std::string name = f.filename().string();
  if (name.size() != 20 || name.rfind("step_", 0) != 0 || f.extension() != ".h5") return -1;
  const std::string digits = name.substr(5, 12);
  if (digits.find_first_not_of("0123456789") != std::string::npos) return -1;
  return std::stoll(digits);
}
}  // namespace

void ParticleSeries::resume_snapshots(const SeriesRecord& record, std::int64_t step) {
  const fs::path dir = out_ / "snapshots";
  std::vector<fs::path> files;
  if (fs::exists(dir))
    for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  const char* fix = ": move it away, or start the run again without --resume";
  for (const auto& f : files) {
    const std::int64_t s = snapshot_step(f);
    if (f.extension() == ".tmp" || s > step) {  // written after the checkpoint: written again
      fs::remove(f);
      continue;
    }
    if (s < 0) continue;  // not a snapshot of ours: left alone
    const auto it = std::find(record.snapshot_steps.begin(), record.snapshot_steps.end(), s);
    if (it == record.snapshot_steps.end())
      throw InputError("'" + f.string() + "' is not a snapshot this run wrote (the checkpoint at step " +
                       std::to_string(step) + " records none at step " + std::to_string(s) + ")" + fix);
    const std::uint32_t crc =
        record.snapshot_crcs[static_cast<std::size_t>(it - record.snapshot_steps.begin())];
    const h5::SealCheck seal = h5::check_seal(f.string());
    if (!seal.ok || seal.crc != crc)
      throw InputError(
          "'" + f.string() + "' is not the snapshot this run wrote at step " + std::to_string(s) + " (" +
          (seal.ok ? std::string("its CRC-32 differs from the checkpoint's") : seal.why) + ")" + fix);
    h5::File h(f.string(), h5::File::Mode::Read);
    record_.snapshot_steps.push_back(s);
    record_.snapshot_crcs.push_back(crc);
    snapshot_times_.push_back(h.attr_double("/", "time"));
    snapshot_particles_.push_back(static_cast<std::size_t>(h.attr_int("/", "particles")));
  }
  for (std::int64_t s : record.snapshot_steps)
    if (std::find(record_.snapshot_steps.begin(), record_.snapshot_steps.end(), s) ==
        record_.snapshot_steps.end())
      throw InputError("the snapshot of step " + std::to_string(s) +
                       " that the checkpoint records is gone from '" + dir.string() +
                       "': restore it, or start the run again without --resume");
}

void ParticleSeries::write(std::int64_t step, double time, const HostParticles& p) {
  if (dump_) {
    const std::string frame = format_dump_frame(step, p);
    if (std::fwrite(frame.data(), 1, frame.size(), dump_.get()) != frame.size() ||
        std::fflush(dump_.get()) != 0)
      throw_output_error(dump_path_.string(), "appending a frame to the dump file", errno);
    record_.dump_bytes += static_cast<std::int64_t>(frame.size());
    record_.dump_crc = crc32_update(record_.dump_crc, frame.data(), frame.size());
  }
  if (snapshots_h5_) write_snapshot(step, time, p);
}

void ParticleSeries::close() { dump_.reset(); }

void ParticleSeries::write_snapshot(std::int64_t step, double time, const HostParticles& p) {
  const fs::path dir = out_ / "snapshots";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw_output_error(dir.string(), "creating the folder", ec.value());
  char name[64];
  std::snprintf(name, sizeof name, "step_%012lld.h5", static_cast<long long>(step));
  const std::uint32_t crc = h5::write_sealed((dir / name).string(), [&](h5::File& f) {
    h5::write_schema(f, h5::kSnapshotSchema);
    f.attr("/", "step", step);
    f.attr("/", "time", time);
    f.attr("/", "particles", static_cast<std::int64_t>(p.size()));
    // Rows sorted by id, as in the dump: the engine's order changes with its
    // history (a resumed run's differs), the snapshot does not.
    std::vector<std::size_t> order(p.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
    std::vector<double> x, v, w, radius;
    std::vector<std::int64_t> id, type;
    for (std::size_t i : order) {
      x.insert(x.end(), p.x[i].begin(), p.x[i].end());
      v.insert(v.end(), p.v[i].begin(), p.v[i].end());
      w.insert(w.end(), p.omega[i].begin(), p.omega[i].end());
      radius.push_back(p.radius[i]);
      id.push_back(p.id[i]);
      type.push_back(p.type[i]);
    }
    f.write("/position", x, 3);
    f.write("/velocity", v, 3);
    f.write("/omega", w, 3);
    f.write("/radius", radius);
    f.write("/id", id);
    f.write("/type", type);
  });
  auto& steps = record_.snapshot_steps;
  const auto it = std::find(steps.begin(), steps.end(), step);
  const std::size_t k = static_cast<std::size_t>(it - steps.begin());
  if (it == steps.end()) {
    steps.push_back(step);
    record_.snapshot_crcs.push_back(crc);
    snapshot_times_.push_back(time);
    snapshot_particles_.push_back(p.size());
  } else {
    record_.snapshot_crcs[k] = crc;
    snapshot_times_[k] = time;
    snapshot_particles_[k] = p.size();
  }
  write_index();
}

void ParticleSeries::write_index() const {
  std::ostringstream os;
  os << "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n <Domain>\n"
     << "  <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (std::size_t k = 0; k < record_.snapshot_steps.size(); ++k) {
    const std::int64_t step = record_.snapshot_steps[k];
    char file[64];
    std::snprintf(file, sizeof file, "snapshots/step_%012lld.h5", static_cast<long long>(step));
    const std::size_t n = snapshot_particles_[k];
    os << "   <Grid Name=\"step " << step << "\" GridType=\"Uniform\">\n"
       << "    <Time Value=\"" << snapshot_times_[k] << "\"/>\n"
       << "    <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n << "\"/>\n"
       << "    <Geometry GeometryType=\"XYZ\"><DataItem Dimensions=\"" << n
       << " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << file
       << ":/position</DataItem></Geometry>\n";
    const char* vec[] = {"velocity", "omega"};
    for (const char* a : vec)
      os << "    <Attribute Name=\"" << a
         << "\" AttributeType=\"Vector\" Center=\"Node\"><DataItem Dimensions=\"" << n
         << " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << file << ":/" << a
         << "</DataItem></Attribute>\n";
    os << "    <Attribute Name=\"radius\" AttributeType=\"Scalar\" Center=\"Node\"><DataItem Dimensions=\""
       << n << "\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << file
       << ":/radius</DataItem></Attribute>\n";
    const char* ints[] = {"id", "type"};
    for (const char* a : ints)
      os << "    <Attribute Name=\"" << a
         << "\" AttributeType=\"Scalar\" Center=\"Node\"><DataItem Dimensions=\"" << n
         << "\" NumberType=\"Int\" Precision=\"8\" Format=\"HDF\">" << file << ":/" << a
         << "</DataItem></Attribute>\n";
    os << "   </Grid>\n";
  }
  os << "  </Grid>\n </Domain>\n</Xdmf>\n";
  write_file_atomic((out_ / "snapshots.xdmf").string(), os.str());
}

}  // namespace kdem
