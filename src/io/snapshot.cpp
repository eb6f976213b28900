#include "kdem/snapshot.hpp"

#include <algorithm>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include "kdem/h5.hpp"

namespace fs = std::filesystem;

namespace kdem {

std::string format_dump_frame(std::int64_t step, const HostParticles& p) {
  std::vector<std::size_t> order(p.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return p.id[a] < p.id[b]; });
  std::string buf;
  buf.reserve(256 + p.size() * 220);
  char tmp[512];
  std::snprintf(tmp, sizeof tmp,
                "ITEM: TIMESTEP\n%lld\nITEM: NUMBER OF ATOMS\n%zu\nITEM: BOX BOUNDS ff ff ff\n",
                static_cast<long long>(step), p.size());
  buf += tmp;
  for (int d = 0; d < 3; ++d) {
    std::snprintf(tmp, sizeof tmp, "%.17g %.17g\n", p.box_lo[d], p.box_hi[d]);
    buf += tmp;
  }
  buf += "ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz\n";
  for (std::size_t k : order) {
    std::snprintf(tmp, sizeof tmp, "%lld %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n",
                  static_cast<long long>(p.id[k]), p.type[k], p.x[k][0], p.x[k][1], p.x[k][2], p.v[k][0],
                  p.v[k][1], p.v[k][2], p.omega[k][0], p.omega[k][1], p.omega[k][2]);
    buf += tmp;
  }
  return buf;
}

void append_dump_frame(std::FILE* file, std::int64_t step, const HostParticles& p) {
  const std::string buf = format_dump_frame(step, p);
  if (std::fwrite(buf.data(), 1, buf.size(), file) != buf.size() || std::fflush(file) != 0)
    throw std::runtime_error("writing a dump frame failed (disk full?)");
}

SnapshotSeries::SnapshotSeries(fs::path out_dir, bool enabled)
    : out_(std::move(out_dir)), enabled_(enabled) {}

void SnapshotSeries::resume(std::int64_t step) {
  if (!enabled_) return;
  entries_.clear();
  const fs::path dir = out_ / "snapshots";
  if (!fs::exists(dir)) return;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  for (const auto& f : files) {
    const std::string name = f.filename().string();
    if (name.rfind("step_", 0) != 0 || f.extension() != ".h5") continue;
    const std::int64_t s = std::stoll(name.substr(5));
    if (s > step) {
      fs::remove(f);
      continue;
    }
    h5::File h(f.string(), h5::File::Mode::Read);
    entries_.push_back(
        {s, h.attr_double("/", "time"), static_cast<std::size_t>(h.attr_int("/", "particles"))});
  }
}

void SnapshotSeries::write(std::int64_t step, double time, const HostParticles& p) {
  if (!enabled_) return;
  const fs::path dir = out_ / "snapshots";
  fs::create_directories(dir);
  char name[64];
  std::snprintf(name, sizeof name, "step_%012lld.h5", static_cast<long long>(step));
  const fs::path tmp = dir / (std::string(name) + ".tmp");
  {
    h5::File f(tmp.string(), h5::File::Mode::Create);
    f.attr("/", "step", step);
    f.attr("/", "time", time);
    f.attr("/", "particles", static_cast<std::int64_t>(p.size()));
    std::vector<double> x, v, w;
    std::vector<std::int64_t> type(p.type.begin(), p.type.end());
    for (std::size_t i = 0; i < p.size(); ++i) {
      x.insert(x.end(), p.x[i].begin(), p.x[i].end());
      v.insert(v.end(), p.v[i].begin(), p.v[i].end());
      w.insert(w.end(), p.omega[i].begin(), p.omega[i].end());
    }
    f.write("/position", x, 3);
    f.write("/velocity", v, 3);
    f.write("/omega", w, 3);
    f.write("/radius", p.radius);
    f.write("/id", std::vector<std::int64_t>(p.id.begin(), p.id.end()));
    f.write("/type", type);
  }
  fs::rename(tmp, dir / name);
  entries_.erase(
      std::remove_if(entries_.begin(), entries_.end(), [&](const Entry& e) { return e.step == step; }),
      entries_.end());
  entries_.push_back({step, time, p.size()});
  write_index();
}

void SnapshotSeries::write_index() const {
  std::ostringstream os;
  os << "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n <Domain>\n"
     << "  <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const Entry& e : entries_) {
    char file[64];
    std::snprintf(file, sizeof file, "snapshots/step_%012lld.h5", static_cast<long long>(e.step));
    const std::size_t n = e.particles;
    os << "   <Grid Name=\"step " << e.step << "\" GridType=\"Uniform\">\n"
       << "    <Time Value=\"" << e.time << "\"/>\n"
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
