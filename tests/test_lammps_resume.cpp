// Checkpoints of LAMMPS scripts (kdem lammps --checkpoint-every, SIGINT, --resume;
// src/lammps_run/script_checkpoint.hpp): a resumed script replays its commands up
// to the checkpoint's run and goes on from the engine's state, so its log, dump,
// printed files and screen are those of the unbroken run, byte for byte; a script
// that no longer runs as it did is refused.
#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <string>

#include "kdem/h5.hpp"
#include "run_outputs.hpp"
#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;
using kdem_test::read_text;
using kdem_test::run_kdem;
using kdem_test::scratch_dir;
using kdem_test::write_text;

// examples/lammps/in.pile (a pile settles in runs of `chunk` steps until quiet,
// then drains), each settle run's ke appended to chunks.txt, a line appended to
// late.txt after the drain, the chunk size read from an included file, and a
// second dump in LAMMPS' %g.
void write_pile_script(const fs::path& dir) {
  std::string script = read_text(fs::path(KDEM_SOURCE_DIR) / "examples/lammps/in.pile");
  const std::string run = "run 1000\n";
  const auto at = script.find(run);
  ASSERT_NE(at, std::string::npos);
  script.replace(at, run.size(),
                 "include chunk.in\nrun ${chunk}\nprint \"$(step) $(ke:%.17g)\" append chunks.txt\n");
  script += "print \"drained at $(step)\" append late.txt\n";
  const std::string modify = "dump_modify d sort id format float %.17g\n";
  ASSERT_NE(script.find(modify), std::string::npos);
  script.replace(script.find(modify), modify.size(),
                 modify + "dump second all custom 700 second.dump id x y\n");
  write_text(dir / "in.pile", script);
  write_text(dir / "chunk.in", "variable chunk equal 1000\n");
}

std::int64_t checkpoint_step(const fs::path& file) {
  kdem::h5::File f(file.string(), kdem::h5::File::Mode::Read);
  return f.attr_int("/", "step");
}

// The files both runs wrote, byte for byte.
void expect_same_files(const fs::path& a, const fs::path& b) {
  for (const char* file :
       {"log.lammps", "pile.dump", "second.dump", "chunks.txt", "late.txt", "atoms.data"}) {
    ASSERT_TRUE(fs::exists(a / file)) << a / file;
    EXPECT_EQ(read_text(b / file), read_text(a / file)) << file;
  }
}

const std::string kDrain = " -var drain_steps 500";

}  // namespace

// The unbroken run A writes checkpoints every 1700 steps; its folder, copied, is
// a run killed after its last checkpoint (every file longer than then). That
// checkpoint is at step 22100, inside the 23rd settle run: the resume replays 22
// runs and the thermo values their `if` read, and goes on mid-run.
TEST(LammpsResume, AResumedScriptWritesWhatTheUnbrokenRunWrote) {
  const fs::path dir = scratch_dir();
  write_pile_script(dir);
  if (HasFatalFailure()) return;
  const auto a = run_kdem(dir, "lammps in.pile" + kDrain + " --out A --checkpoint-every 1700 > A.txt");
  ASSERT_EQ(a.exit_code, 0) << a.output << read_text(dir / "A.txt");
  const std::string screen = read_text(dir / "A.txt");
  const auto settled = screen.find("> settled at step ");
  ASSERT_NE(settled, std::string::npos) << screen;
  const long settle_end = std::stol(screen.substr(settled + 18));
  const std::int64_t step = checkpoint_step(dir / "A" / "checkpoint.h5");
  ASSERT_LT(step, settle_end) << "the checkpoint is not in the settle loop: the test replays no loop";
  ASSERT_NE(step % 1000, 0) << "the checkpoint is at a run's end: the test resumes no run mid-way";
  ASSERT_GT(step, 2 * 1000) << "fewer than two runs to replay";

  fs::copy(dir / "A", dir / "B", fs::copy_options::recursive);
  const auto b = run_kdem(dir, "lammps --resume B > B.txt");
  ASSERT_EQ(b.exit_code, 0) << b.output << read_text(dir / "B.txt");
  EXPECT_NE(b.output.find("resumed at step " + std::to_string(step)), std::string::npos) << b.output;
  expect_same_files(dir / "A", dir / "B");
  // The screen from the checkpoint on: the unbroken run's last lines.
  const std::string resumed = read_text(dir / "B.txt");
  ASSERT_GT(resumed.size(), 100u);
  ASSERT_LT(resumed.size(), screen.size());
  EXPECT_EQ(screen.substr(screen.size() - resumed.size()), resumed);
  // The summary says what the unbroken run's does.
  const std::string summary = read_text(dir / "B" / "summary.json");
  EXPECT_NE(summary.find("\"status\": \"ok\""), std::string::npos) << summary;
  EXPECT_NE(summary.find("\"steps\": " + std::to_string(settle_end + 500)), std::string::npos) << summary;
}

// SIGINT stops the script after a step with a checkpoint (exit 130, summary
// status "interrupted"); --resume then finishes it as the unbroken run.
TEST(LammpsResume, SigintStopsTheScriptWithACheckpointAndResumeFinishesIt) {
  const fs::path dir = scratch_dir();
  write_pile_script(dir);
  if (HasFatalFailure()) return;
  const std::string drain = " -var drain_steps 150000";
  const auto u = run_kdem(dir, "lammps in.pile" + drain + " --out U > U.txt", 1);
  ASSERT_EQ(u.exit_code, 0) << u.output;
  const pid_t pid = kdem_test::spawn_kdem(
      dir, {"lammps", "in.pile", "-var", "drain_steps", "150000", "--out", "S", "--checkpoint-every", "4000"},
      1, dir / "S.txt");
  ASSERT_GT(pid, 0);
  int status = 0;
  const bool ready = kdem_test::wait_until(
      pid,
      [&] { return fs::exists(dir / "S" / "checkpoint.h5") && fs::exists(dir / "S" / "late.txt") == false; },
      120, status);
  ASSERT_TRUE(ready) << "the run ended first (status " << status << "):\n" << read_text(dir / "S.txt");
  kill(pid, SIGINT);
  const int st = kdem_test::wait_exit(pid, 60);
  ASSERT_TRUE(WIFEXITED(st)) << st;
  const std::string said = read_text(dir / "S.txt");
  ASSERT_EQ(WEXITSTATUS(st), 130) << said;
  EXPECT_NE(said.find("stopped by signal " + std::to_string(SIGINT)), std::string::npos) << said;
  EXPECT_NE(said.find("kdem lammps --resume"), std::string::npos) << said;
  EXPECT_NE(read_text(dir / "S" / "summary.json").find("\"status\": \"interrupted\""), std::string::npos);
  EXPECT_FALSE(fs::exists(dir / "S" / "late.txt")) << "the script went on after the signal";
  const auto r = run_kdem(dir, "lammps --resume S > R.txt", 1);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  expect_same_files(dir / "U", dir / "S");
}

// A checkpoint in the second simulation of a script that `clear`s between
// them: the first simulation is replayed (its steps from 0 again after the
// clear) and the second resumed mid-run; both dumps and the log are the
// unbroken run's.
TEST(LammpsResume, AScriptResumesAfterAClear) {
  const fs::path dir = scratch_dir();
  write_text(dir / "in.clear",
             kdem_test::kTwoSimulations + R"LMP(dump d all custom 1000 slide-${mu}.dump id type x y z vx vy vz
thermo 1000
thermo_style custom step ke
run 4000
print "> mu ${mu}: ke $(ke:%.12e)"
run 4000
next mu
jump SELF simulation
)LMP");
  const auto a = run_kdem(dir, "lammps in.clear --out A --checkpoint-every 3000 > A.txt");
  ASSERT_EQ(a.exit_code, 0) << a.output << read_text(dir / "A.txt");
  // The last checkpoint: step 6000 of the second simulation, in its second run.
  ASSERT_EQ(checkpoint_step(dir / "A" / "checkpoint.h5"), 6000);
  fs::copy(dir / "A", dir / "B", fs::copy_options::recursive);
  const auto b = run_kdem(dir, "lammps --resume B > B.txt");
  ASSERT_EQ(b.exit_code, 0) << b.output << read_text(dir / "B.txt");
  EXPECT_NE(b.output.find("resumed at step 6000 (run 4,"), std::string::npos) << b.output;
  for (const char* file : {"log.lammps", "slide-0.02.dump", "slide-0.9.dump", "summary.json", "atoms-2.data"})
    EXPECT_EQ(read_text(dir / "B" / file), read_text(dir / "A" / file)) << file;
}

// What cannot be resumed is refused (exit 2) and names why, before a step runs.
TEST(LammpsResume, AScriptThatNoLongerRunsAsItDidIsRefused) {
  const fs::path dir = scratch_dir();
  write_pile_script(dir);
  if (HasFatalFailure()) return;
  const auto a = run_kdem(dir, "lammps in.pile" + kDrain + " --out A --checkpoint-every 1700 > A.txt");
  ASSERT_EQ(a.exit_code, 0) << a.output;
  const std::string log = read_text(dir / "A" / "log.lammps");
  const auto refused = [&](const std::string& args, const std::string& why) {
    fs::remove_all(dir / "B");
    fs::copy(dir / "A", dir / "B", fs::copy_options::recursive);
    const auto r = run_kdem(dir, "lammps " + args);
    EXPECT_EQ(r.exit_code, 2) << args << ": " << r.output;
    EXPECT_NE(r.output.find(why), std::string::npos) << args << ": " << r.output;
    EXPECT_EQ(read_text(dir / "B" / "log.lammps"), log) << args << ": the log was touched";
  };
  refused("--resume B in.pile", "takes no script");
  refused("--resume B -var drain_steps 10", "takes no script and no other option");
  refused("--resume B --out C", "takes no script and no other option");
  refused("--resume B --checkpoint-every 10", "takes no script and no other option");
  refused("--resume " + (dir / "none").string(), "no checkpoint there");
  // The included chunk size changed: the first run is no longer the one recorded.
  write_text(dir / "chunk.in", "variable chunk equal 900\n");
  refused("--resume B", "run 1 of the script is not the one the checkpoint recorded");
  write_text(dir / "chunk.in", "variable chunk equal 1000\n");
  // The script's text changed.
  write_text(dir / "in.pile", read_text(dir / "in.pile") + "# an edit\n");
  refused("--resume B", "the script is not the one");
  // A damaged checkpoint.
  fs::remove_all(dir / "B");
  fs::copy(dir / "A", dir / "B", fs::copy_options::recursive);
  const std::string ck = read_text(dir / "B" / "checkpoint.h5");
  write_text(dir / "B" / "checkpoint.h5", ck.substr(0, ck.size() / 2));
  const auto d = run_kdem(dir, "lammps --resume B");
  EXPECT_EQ(d.exit_code, 2) << d.output;
  EXPECT_NE(d.output.find("cannot resume from it"), std::string::npos) << d.output;
}
