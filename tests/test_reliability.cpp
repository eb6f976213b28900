// Nothing lost (docs/reliability.md): sealed HDF5 files are checked before HDF5
// parses them; a resumed run goes on from the latest sound checkpoint generation
// and refuses outputs that are not the ones it wrote; a file-size limit stops a
// run with an output error, its last checkpoint intact, and a resume then
// finishes it with the outputs of an uninterrupted run.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "kdem/errors.hpp"
#include "kdem/h5.hpp"
#include "run_outputs.hpp"
#include "test_util.hpp"
#include "tiny_hopper.hpp"

namespace fs = std::filesystem;
using namespace kdem_test;

namespace {

std::string bytes_of(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const fs::path& p, const std::string& b) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out << b;
}

// The file with one byte changed (its bits inverted) at `offset`.
void flip_byte(const fs::path& p, std::size_t offset) {
  std::string b = bytes_of(p);
  ASSERT_LT(offset, b.size()) << p;
  b[offset] = static_cast<char>(~b[offset]);
  write_bytes(p, b);
}

std::uint32_t write_sample(const fs::path& p) {
  return kdem::h5::write_sealed(p.string(), [](kdem::h5::File& f) {
    f.attr("/", "kind", std::string("sample"));
    std::vector<double> v(1000);
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = 0.5 * static_cast<double>(i);
    f.write("/data/v", v);
  });
}

// The output (summary and log) of `kdem ARGS` in dir on one thread, with the
// shell line `limit` (such as "ulimit -f 100") before it.
CommandResult kdem_limited(const fs::path& dir, const std::string& args, const std::string& limit = "") {
  return kdem_in(dir, args, 1, 300, limit);
}

}  // namespace

// ================================================================================
// 1. Sealed files
// ================================================================================

TEST(Sealed, DamageOfAnyKindIsFoundBeforeHdf5ReadsTheFile) {
  const fs::path dir = scratch_dir();
  const fs::path good = dir / "good.h5";
  const std::uint32_t crc = write_sample(good);
  const kdem::h5::SealCheck ok = kdem::h5::check_seal(good.string());
  ASSERT_TRUE(ok.ok) << ok.why;
  EXPECT_EQ(ok.crc, crc);
  EXPECT_FALSE(fs::exists(dir / "good.h5.tmp"));
  {
    kdem::h5::File f(good.string(), kdem::h5::File::Mode::ReadSealed);
    EXPECT_EQ(f.attr_string("/", "kind"), "sample");
    EXPECT_EQ(f.read_double("/data/v").at(999), 499.5);
  }
  const std::string bytes = bytes_of(good);
  struct Case {
    std::string name, expected;
    std::string contents;
  };
  std::vector<Case> cases = {{"truncated", "truncated", bytes.substr(0, bytes.size() - 1)},
                             {"longer", "bytes more", bytes + "x"},
                             {"empty", "not a sealed kdem HDF5 file", ""}};
  // One byte changed: in the data, at the very end, in the seal's CRC digits.
  for (std::size_t at : {bytes.size() / 2, bytes.size() - 1, std::size_t{600}}) {
    std::string b = bytes;
    b[at] = static_cast<char>(~b[at]);
    cases.push_back({"byte " + std::to_string(at), "changed after it was written", b});
  }
  std::string seal = bytes;
  seal[bytes.find("crc32 ") + 6] = seal[bytes.find("crc32 ") + 6] == '0' ? '1' : '0';
  cases.push_back({"seal digit", "changed after it was written", seal});
  for (const Case& c : cases) {
    const fs::path p = dir / ("bad-" + std::to_string(&c - cases.data()) + ".h5");
    write_bytes(p, c.contents);
    const kdem::h5::SealCheck check = kdem::h5::check_seal(p.string());
    EXPECT_FALSE(check.ok) << c.name;
    EXPECT_NE(check.why.find(c.expected), std::string::npos) << c.name << ": " << check.why;
    EXPECT_THROW(kdem::h5::File(p.string(), kdem::h5::File::Mode::ReadSealed), std::runtime_error) << c.name;
  }
  // An HDF5 file without a seal (another program's, or an older kdem's).
  const fs::path plain = dir / "plain.h5";
  H5Fclose(H5Fcreate(plain.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT));
  EXPECT_NE(kdem::h5::check_seal(plain.string()).why.find("no kdem seal"), std::string::npos);
  // Not files at all: never opened, so a device cannot hang the reader.
  EXPECT_NE(kdem::h5::check_seal(dir.string()).why.find("not a regular file"), std::string::npos);
  EXPECT_NE(kdem::h5::check_seal("/dev/zero").why.find("not a regular file"), std::string::npos);
  EXPECT_NE(kdem::h5::check_seal((dir / "none.h5").string()).why.find("does not exist"), std::string::npos);
}

TEST(Sealed, AWriteThatFailsLeavesTheOldFileAndNoTemporary) {
  const fs::path dir = scratch_dir();
  const fs::path p = dir / "out.h5";
  write_sample(p);
  const std::string before = bytes_of(p);
  // The contents fail half-way (a dataset HDF5 cannot create: its parent is a dataset).
  EXPECT_THROW(kdem::h5::write_sealed(p.string(),
                                      [](kdem::h5::File& f) {
                                        f.write("/a", std::vector<double>{1.0});
                                        f.write("/a/b", std::vector<double>{2.0});
                                      }),
               kdem::OutputError);
  EXPECT_EQ(bytes_of(p), before) << "the old file was touched";
  EXPECT_FALSE(fs::exists(dir / "out.h5.tmp")) << "a failed write left its temporary";
  // A folder that does not exist: an output error naming the file.
  try {
    write_sample(dir / "missing" / "x.h5");
    ADD_FAILURE() << "no error";
  } catch (const kdem::OutputError& e) {
    EXPECT_NE(std::string(e.what()).find("x.h5"), std::string::npos) << e.what();
  }
}

// ================================================================================
// 2. Checkpoint generations and the files a resumed run appends to
// ================================================================================

namespace {

const std::vector<std::string> kSeriesOptions = {"--set", "output.dump=\"dump.txt\"",
                                                 "--set", "output.snapshots_h5=true",
                                                 "--set", "output.dump_every=2000"};

// The same options on a shell command line.
std::string series_args() {
  return " --set 'output.dump=\"dump.txt\"' --set output.snapshots_h5=true --set output.dump_every=2000";
}

std::int64_t checkpoint_step(const fs::path& file) {
  try {
    kdem::h5::File f(file.string(), kdem::h5::File::Mode::Read);
    return f.attr_int("/", "step");
  } catch (const std::exception&) {
    return -1;
  }
}

// Every dataset and attribute of two HDF5 files equal, bit for bit.
void expect_same_h5(const fs::path& a, const fs::path& b) {
  const H5Contents ca = read_h5(a), cb = read_h5(b);
  ASSERT_TRUE(ca.ok && cb.ok) << a << " " << b;
  EXPECT_EQ(ca.attributes, cb.attributes) << a;
  ASSERT_EQ(ca.datasets.size(), cb.datasets.size()) << a;
  for (const auto& [name, d] : ca.datasets) {
    ASSERT_TRUE(cb.datasets.count(name)) << a << ": " << name;
    EXPECT_EQ(d.bits, cb.datasets.at(name).bits) << a << ": " << name;
  }
}

// The outputs of run `b` are those of the uninterrupted run `a`: run.h5, the
// summary (but its timings), the dump byte for byte, every snapshot.
void expect_same_outputs(const fs::path& a, const fs::path& b, bool series) {
  const std::set<std::string> timings = {"wall_seconds", "particle_steps_per_second", "list_builds",
                                         "memory_bytes", "memory_bytes_per_particle"};
  expect_same_run_h5(a / "run.h5", b / "run.h5", {}, b.string());
  expect_same_summary(a / "summary.json", b / "summary.json", timings, b.string());
  if (!series) return;
  EXPECT_EQ(bytes_of(a / "dump.txt"), bytes_of(b / "dump.txt")) << b / "dump.txt";
  EXPECT_EQ(bytes_of(a / "snapshots.xdmf"), bytes_of(b / "snapshots.xdmf"));
  std::set<std::string> na, nb;
  for (const auto& e : fs::directory_iterator(a / "snapshots")) na.insert(e.path().filename().string());
  for (const auto& e : fs::directory_iterator(b / "snapshots")) nb.insert(e.path().filename().string());
  EXPECT_EQ(na, nb);
  for (const auto& n : na)
    if (nb.count(n)) expect_same_h5(a / "snapshots" / n, b / "snapshots" / n);
}

// A run of the tiny hopper into dir/name with checkpoints every 500 steps (and
// the dump and snapshots when `series`), killed once both generations are on disk
// and the last is at `min_step` or later.
void kill_after_two_generations(const fs::path& dir, const std::string& name, bool series,
                                std::int64_t min_step) {
  std::vector<std::string> args = {
      "run", "scene.toml", "--set", "output.dir=\"" + name + "\"", "--set", "output.checkpoint_every=500"};
  if (series) args.insert(args.end(), kSeriesOptions.begin(), kSeriesOptions.end());
  const pid_t pid = spawn_kdem(dir, args, 1, dir / (name + ".log"));
  ASSERT_GT(pid, 0);
  int status = 0;
  const fs::path out = dir / name;
  const bool ready = wait_until(
      pid,
      [&] {
        return fs::exists(out / "checkpoint.prev.h5") && checkpoint_step(out / "checkpoint.h5") >= min_step;
      },
      240, status);
  ASSERT_TRUE(ready) << "the run ended (status " << status << ") first:\n"
                     << read_text(dir / (name + ".log"));
  kill(pid, SIGKILL);
  const int st = wait_exit(pid, 60);
  ASSERT_TRUE(WIFSIGNALED(st)) << st;
}

void copy_dir(const fs::path& from, const fs::path& to) {
  fs::remove_all(to);
  fs::copy(from, to, fs::copy_options::recursive);
}

}  // namespace

// Schema versions: kdem's files carry the root attribute "schema"; a reader
// refuses a newer one with the versions named (never reads it as damaged, which
// would run it again over a newer kdem's output), and takes a file without it
// as schema 1 (an older kdem's).
TEST(Schema, ANewerFileIsRefusedByNameAndAnOlderOneIsRead) {
  const fs::path dir = scratch_dir();
  auto pile_of_schema = [&](const fs::path& p, std::int64_t schema) {
    kdem::h5::write_sealed(p.string(), [&](kdem::h5::File& f) {
      f.attr("/", "kind", std::string("kdem hopper pile"));
      if (schema > 0) kdem::h5::write_schema(f, schema);
    });
  };
  pile_of_schema(dir / "newer.h5", kdem::h5::kPileSchema + 1);
  pile_of_schema(dir / "none.h5", 0);
  {
    kdem::h5::File newer((dir / "newer.h5").string(), kdem::h5::File::Mode::ReadSealed);
    try {
      kdem::h5::check_schema(newer, "newer.h5", "settled pile", kdem::h5::kPileSchema);
      ADD_FAILURE() << "a newer schema was read";
    } catch (const kdem::InputError& e) {
      EXPECT_NE(
          std::string(e.what()).find("a settled pile of schema 2, written by a newer kdem; this kdem reads "
                                     "settled pile up to schema 1"),
          std::string::npos)
          << e.what();
    }
    kdem::h5::File none((dir / "none.h5").string(), kdem::h5::File::Mode::ReadSealed);
    EXPECT_NO_THROW(kdem::h5::check_schema(none, "none.h5", "settled pile", kdem::h5::kPileSchema));
  }
  // Through kdem: a drain from the newer pile stops with exit 2 and the versions.
  write_text(dir / "scene.toml", kTinyHopperScene);
  const CommandResult r = kdem_limited(dir, "run scene.toml --set hopper.pile=newer.h5 --set output.dir=o");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("written by a newer kdem"), std::string::npos) << r.output;
  // kdem's own files say their schema.
  const CommandResult run = kdem_limited(dir, "run scene.toml --set output.dir=own");
  ASSERT_EQ(run.exit_code, 0) << run.output;
  kdem::h5::File own((dir / "own" / "run.h5").string(), kdem::h5::File::Mode::ReadSealed);
  EXPECT_EQ(own.attr_int("/", "schema"), kdem::h5::kRunSchema);
}

TEST(CheckpointGenerations, ADamagedLastOneFallsBackToTheOneBeforeAndDamageOfBothStops) {
  const fs::path dir = scratch_dir();
  write_text(dir / "scene.toml", kTinyHopperScene);
  const auto a = kdem_limited(dir, "run scene.toml --set 'output.dir=\"A\"'" + series_args());
  ASSERT_EQ(a.exit_code, 0) << a.output;
  kill_after_two_generations(dir, "K", true, 20000);
  if (HasFatalFailure()) return;
  const std::int64_t last = checkpoint_step(dir / "K" / "checkpoint.h5");
  const std::int64_t prev = checkpoint_step(dir / "K" / "checkpoint.prev.h5");
  ASSERT_GT(last, prev);
  ASSERT_GT(prev, 0);

  // Both damaged (one truncated, one with a byte changed): a clear stop, nothing touched.
  copy_dir(dir / "K", dir / "both");
  const std::string ck = bytes_of(dir / "both" / "checkpoint.h5");
  write_bytes(dir / "both" / "checkpoint.h5", ck.substr(0, ck.size() / 2));
  flip_byte(dir / "both" / "checkpoint.prev.h5", ck.size() / 3);
  const std::string cut = bytes_of(dir / "both" / "checkpoint.h5");
  const std::string flipped = bytes_of(dir / "both" / "checkpoint.prev.h5");
  const auto rb = kdem_limited(dir, "run --resume both");
  EXPECT_EQ(rb.exit_code, 2) << rb.output;
  for (const char* word : {"no sound checkpoint", "checkpoint.h5: it is truncated",
                           "checkpoint.prev.h5: its contents changed", "without --resume"})
    EXPECT_NE(rb.output.find(word), std::string::npos) << word << " not in:\n" << rb.output;
  EXPECT_EQ(bytes_of(dir / "both" / "checkpoint.h5"), cut);
  EXPECT_EQ(bytes_of(dir / "both" / "checkpoint.prev.h5"), flipped);
  EXPECT_FALSE(fs::exists(dir / "both" / "run.h5"));

  // The last one damaged: the run goes on from the one before, sets the damaged
  // one aside and ends with the uninterrupted run's outputs.
  flip_byte(dir / "K" / "checkpoint.h5", bytes_of(dir / "K" / "checkpoint.h5").size() / 2);
  const auto rk = kdem_limited(dir, "run --resume K");
  ASSERT_EQ(rk.exit_code, 0) << rk.output;
  EXPECT_NE(rk.output.find("damaged"), std::string::npos) << rk.output;
  EXPECT_NE(rk.output.find("going on from K/checkpoint.prev.h5"), std::string::npos) << rk.output;
  EXPECT_NE(rk.output.find("resuming at step " + std::to_string(prev)), std::string::npos) << rk.output;
  EXPECT_TRUE(fs::exists(dir / "K" / "checkpoint.h5.damaged"));
  EXPECT_FALSE(fs::exists(dir / "K" / "checkpoint.h5") || fs::exists(dir / "K" / "checkpoint.prev.h5"))
      << "a finished run removes its checkpoints";
  expect_same_outputs(dir / "A", dir / "K", true);
}

TEST(CheckpointGenerations, AResumeRefusesADumpOrSnapshotsItDidNotWrite) {
  const fs::path dir = scratch_dir();
  write_text(dir / "scene.toml", kTinyHopperScene);
  kill_after_two_generations(dir, "K", true, 12000);
  if (HasFatalFailure()) return;
  struct Case {
    std::string name, expected;
    std::function<void(const fs::path&)> damage;
  };
  const std::vector<Case> cases = {
      {"dump changed", "changed after the checkpoint",
       [](const fs::path& d) { flip_byte(d / "dump.txt", 100); }},
      {"dump cut", "fewer than",
       [](const fs::path& d) { fs::resize_file(d / "dump.txt", fs::file_size(d / "dump.txt") / 4); }},
      {"dump gone", "is gone", [](const fs::path& d) { fs::remove(d / "dump.txt"); }},
      {"foreign snapshot", "is not a snapshot this run wrote",
       [](const fs::path& d) {
         fs::copy_file(d / "snapshots" / "step_000000000000.h5", d / "snapshots" / "step_000000000001.h5");
       }},
      {"snapshot changed", "is not the snapshot this run wrote",
       [](const fs::path& d) { flip_byte(d / "snapshots" / "step_000000002000.h5", 3000); }},
      {"snapshot gone", "is gone",
       [](const fs::path& d) { fs::remove(d / "snapshots" / "step_000000002000.h5"); }},
  };
  for (const Case& c : cases) {
    const fs::path d = dir / "case";
    copy_dir(dir / "K", d);
    c.damage(d);
    const auto r = kdem_limited(dir, "run --resume case");
    EXPECT_EQ(r.exit_code, 2) << c.name << ":\n" << r.output;
    EXPECT_NE(r.output.find(c.expected), std::string::npos) << c.name << ":\n" << r.output;
    EXPECT_FALSE(fs::exists(d / "run.h5")) << c.name;
  }
}

// ================================================================================
// 3. Full disks: a file-size limit (ulimit -f) on the dump and on a checkpoint
// ================================================================================

TEST(FullDisk, AFileSizeLimitStopsTheRunWithItsCheckpointIntactAndResumeFinishesIt) {
  const fs::path dir = scratch_dir();
  write_text(dir / "scene.toml", kTinyHopperScene);
  const auto a = kdem_limited(dir, "run scene.toml --set 'output.dir=\"A\"'" + series_args());
  ASSERT_EQ(a.exit_code, 0) << a.output;
  const auto a0 = kdem_limited(dir, "run scene.toml --set 'output.dir=\"A0\"'");
  ASSERT_EQ(a0.exit_code, 0) << a0.output;

  // The dump reaches a 512 KiB limit (the whole dump is ~1 MiB; a checkpoint ~0.1 MiB).
  ASSERT_GT(fs::file_size(dir / "A" / "dump.txt"), 800u << 10);
  const auto d = kdem_limited(
      dir, "run scene.toml --set 'output.dir=\"D\"' --set output.checkpoint_every=500" + series_args(),
      "ulimit -f 512");
  EXPECT_EQ(d.exit_code, 4) << d.output;
  EXPECT_NE(d.output.find("D/dump.txt"), std::string::npos) << d.output;
  EXPECT_NE(d.output.find("file-size limit"), std::string::npos) << d.output;
  EXPECT_TRUE(kdem::h5::check_seal((dir / "D" / "checkpoint.h5").string()).ok);
  for (const auto& e : fs::recursive_directory_iterator(dir / "D"))
    EXPECT_NE(e.path().extension(), ".tmp") << e.path() << " left behind";
  const auto rd = kdem_limited(dir, "run --resume D");
  ASSERT_EQ(rd.exit_code, 0) << rd.output;
  expect_same_outputs(dir / "A", dir / "D", true);

  // A checkpoint larger than the limit: the next checkpoint write fails, the one
  // the run resumed from stays as it was.
  kill_after_two_generations(dir, "C", false, 8000);
  if (HasFatalFailure()) return;
  const std::string before = bytes_of(dir / "C" / "checkpoint.h5");
  const std::string limit = "ulimit -f " + std::to_string(before.size() / 2048);
  const auto c = kdem_limited(dir, "run --resume C", limit);
  EXPECT_EQ(c.exit_code, 4) << c.output;
  EXPECT_NE(c.output.find("C/checkpoint.new.h5"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("intact"), std::string::npos) << c.output;
  EXPECT_EQ(bytes_of(dir / "C" / "checkpoint.h5"), before) << "the last checkpoint changed";
  EXPECT_FALSE(fs::exists(dir / "C" / "checkpoint.new.h5.tmp"));
  const auto rc = kdem_limited(dir, "run --resume C");
  ASSERT_EQ(rc.exit_code, 0) << rc.output;
  expect_same_outputs(dir / "A0", dir / "C", false);
}
