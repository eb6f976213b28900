// The LAMMPS command language (include/kdem/lammps_input.hpp) against Debian's
// lmp: the same scripts, the same printed lines; and the contract with the
// caller's commands (order, words, where an error is).
#include <gtest/gtest.h>

#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"
#include "test_util.hpp"

namespace {

namespace fs = std::filesystem;
using kdem::lammps::Command;
using kdem::lammps::Interpreter;
using kdem_test::CommandResult;
using kdem_test::have_lammps;
using kdem_test::marked_lines;
using kdem_test::read_text;
using kdem_test::run_command;
using kdem_test::scratch_dir;
using kdem_test::write_text;

double no_thermo(const std::string& keyword) {
  throw kdem::InputError("no thermo keyword " + keyword + " here");
}

// The script run by lmp (with -var arguments) and by the interpreter: the marked lines of each.
std::pair<std::vector<std::string>, std::vector<std::string>> both(const fs::path& dir,
                                                                   const std::string& vars) {
  const CommandResult r =
      run_command(std::string("'") + KDEM_LMP + "' -in in.script -log none -screen screen.txt " + vars, dir);
  EXPECT_EQ(r.exit_code, 0) << r.output << read_text(dir / "screen.txt");
  std::ostringstream screen;
  Interpreter interpreter(
      screen, [](const Command& c) { ADD_FAILURE() << "unexpected command " << c.words[0]; }, no_thermo);
  std::istringstream words(vars);
  for (std::string flag, name, value; words >> flag >> name >> value;)
    interpreter.define_command_line_variable(name, {value});
  const fs::path cwd = fs::current_path();
  fs::current_path(dir);  // include and jump name files as lmp sees them
  interpreter.run_file("in.script");
  fs::current_path(cwd);
  return {marked_lines(screen.str()), marked_lines(read_text(dir / "screen.txt"))};
}

TEST(LammpsInput, FormulasAndSubstitutionPrintWhatLammpsPrints) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir() / "lammps-formulas";
  fs::create_directories(dir);
  write_text(dir / "in.script", R"LMP(# precedence, formats, functions, references
variable a equal 2^3^2
print "> A $a"
variable b equal -2^2+!0
print "> B $b"
variable c equal 7%3+10/4
print "> C ${c} $(1/3) $(sqrt(2)*2:%.3f)"
variable e equal "1/3 + 2*(1-0.5) >= 1 && 3 < 2 || 1 == 1"
print "> E ${e} $(1e20) $(1e-7) $(3.0) $(-0.5)"
print "> G $(floor(2.7)) $(ceil(2.1)) $(round(2.5)) $(round(-2.5)) $(abs(-3)) $(ln(1)) $(exp(0)) &
 $(atan2(1,1)) $(log(1000)) $(cos(0)) $(7%2.5)"
variable x equal v_c*2
variable s string hello   # a comment after a value
print '> X ${x} ${s} #not a comment'
print "> F $(1.5:%10.4e) $(2.25:%.3fabc) $(1/7:% 8.2f)"
)LMP");
  const auto [kdem, lmp] = both(dir, "");
  EXPECT_EQ(kdem.size(), 7u);
  EXPECT_EQ(kdem, lmp);
}

TEST(LammpsInput, LoopsJumpsIfsAndIncludesRunAsInLammps) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir() / "lammps-flow";
  fs::create_directories(dir);
  write_text(dir / "in.part", "print \"> included with n=$n\"\n");
  write_text(dir / "in.script", R"LMP(variable n loop 3 pad
variable name index first second third
label top
print "> n=$n name=${name}"
if "$n == 2" then "print '> two'" elif "$n == 3" "print '> three'" "print '> still three'" else "print '> not two'"
include in.part
next name
next n
jump SELF top
variable seed index 7
print "> seed ${seed} opening ${opening}"
variable k loop 2 4
label again
print "> k=$k"
next k
jump in.script again
variable gone index 1
variable gone delete
jump SELF skip
print "> never ${gone}"
label skip
print "> after the skip"
variable u universe alpha beta
variable w uloop 2
variable one world solo
label world
print "> u=$u w=$w ${one}"
next u w
jump SELF world
partition yes 1 print "> partition 1 only"
partition no 1 print "> never here"
partition yes *1 print "> 1 is in *1"
partition   yes 1   print '> quoted "words" and   spaces'
)LMP");
  // With one partition universe and uloop walk as index and loop, a world
  // variable has one value and `partition yes 1` is this one, which runs the
  // rest of its line as written (quotes within quotes kept).
  // The second jump reads in.script again from its top: `seed` and `opening`
  // keep their values, the loop over n is over, and k walks on. The last jump
  // skips lines that name variables gone by then ($n, ${gone}): lines skipped
  // to a label are not substituted.
  const auto [kdem, lmp] = both(dir, "-var opening 14 -var seed 3");
  EXPECT_GE(kdem.size(), 16u);
  EXPECT_EQ(kdem, lmp);
}

TEST(LammpsInput, TheSettleLoopRunsUntilTheThermoKeywordIsQuiet) {
  const fs::path dir = scratch_dir() / "lammps-settle";
  fs::create_directories(dir);
  write_text(dir / "in.settle", R"LMP(variable ke equal ke
run 1000
label settle
run 1000 post no
if "${ke} > 0.1" then "jump SELF settle"
print "> settled after $(step) steps"
)LMP");
  std::vector<std::string> commands;
  double energy = 1.0;
  long step = 0;
  std::ostringstream screen;
  Interpreter interpreter(
      screen,
      [&](const Command& c) {
        std::string line = std::to_string(c.line);
        for (const auto& w : c.words) line += " " + w;
        commands.push_back(line);
        step += std::stol(c.words.at(1));
        energy *= 0.5;
      },
      [&](const std::string& k) { return k == "ke"     ? energy
                                         : k == "step" ? double(step)
                                                       : no_thermo(k); });
  interpreter.run_file(dir / "in.settle");
  // ke 1 -> 0.5 (the first run) -> 0.25 -> 0.125 -> 0.0625, not above 0.1: three
  // runs of the loop.
  ASSERT_EQ(commands.size(), 4u);
  EXPECT_EQ(commands[0], "2 run 1000");
  EXPECT_EQ(commands[3], "4 run 1000 post no");
  EXPECT_EQ(screen.str(), "> settled after 4000 steps\n");
}

// A script may include itself: a recursion an `if` ends runs as in lmp (and the
// pre-check reads each file once), and one that never ends stops where lmp stops,
// at 16 open scripts, with the chain of files named.
TEST(LammpsInput, IncludesNestAsDeepAsLammpsAllows) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir() / "lammps-nesting";
  fs::create_directories(dir);
  write_text(dir / "in.script", R"LMP(variable d loop 6
print "> depth $d"
if "$d < 6" then "next d" "include in.script"
)LMP");
  Interpreter::check_commands(dir / "in.script", {});
  const auto [kdem, lmp] = both(dir, "");
  EXPECT_EQ(kdem.size(), 6u);
  EXPECT_EQ(kdem, lmp);

  write_text(dir / "in.script", "variable d loop 100\nprint \"> depth $d\"\nnext d\ninclude in.script\n");
  const CommandResult r = run_command(std::string("'") + KDEM_LMP + "' -in in.script -log none", dir);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("Too many nested levels of input scripts"), std::string::npos) << r.output;
  std::ostringstream screen;
  Interpreter interpreter(
      screen, [](const Command& c) { ADD_FAILURE() << "unexpected command " << c.words[0]; }, no_thermo);
  const fs::path cwd = fs::current_path();
  fs::current_path(dir);
  std::string error = "no error";
  try {
    interpreter.run_file("in.script");
  } catch (const kdem::InputError& e) {
    error = e.what();
  }
  fs::current_path(cwd);
  EXPECT_EQ(marked_lines(screen.str()), marked_lines(r.output));
  EXPECT_EQ(marked_lines(screen.str()).size(), 16u);
  EXPECT_NE(error.find("in.script:4: include: too many nested levels of input scripts (16"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find("in.script -> in.script -> in.script"), std::string::npos) << error;
}

// A log's lines without LAMMPS' own (its banner, its thread note, its wall time).
std::string without_lammps_lines(const std::string& text) {
  std::istringstream in(text);
  std::string kept;
  for (std::string line; std::getline(in, line);)
    if (line.rfind("LAMMPS (", 0) != 0 && line.rfind("OMP_NUM_THREADS", 0) != 0 &&
        line.rfind("  using ", 0) != 0 && line.rfind("Total wall time", 0) != 0)
      kept += line + "\n";
  return kept;
}

// echo (each command as read, then after each substitution, from if branches
// too, none of a jump's skipped lines), triple-quoted text over several lines
// (a # or a " inside it is text), log FILE [append] and log none, print's
// file, append and screen: screen, logs and files as lmp writes them, byte for
// byte, with lmp's -echo log (its default) and -echo both.
TEST(LammpsInput, EchoLogAndPrintWriteWhatLammpsWrites) {
  ASSERT_TRUE(have_lammps()) << "lmp (Debian lammps) is needed";
  const fs::path dir = scratch_dir() / "lammps-echo";
  const std::string script = R"LMP(variable a equal 2
variable b index x y
variable d equal $a+${a}*$(v_a*3)   # three substitutions, three echoes
print "a=$a b=${b}"   # a comment
print &
  "continued $(v_a*3)"
if "$a > 1" then "print yes" "variable e equal $(v_a*2)"
label top
variable n loop 2
print "n=$n"
next n
jump SELF top
print """
line one $a
  line two # not a comment
"""
print """one line"""
variable s string """x y"""
print "s=${s}"
print """a "quoted" word""" # a comment after it
echo both
print "c=$d" screen no
print "to file" file f.txt
print "appended" append f.txt screen yes universe yes
echo screen
print "screen echo"
echo none
print "no echo"
echo log
log sub.log
print "in sub"
log sub.log append
print "appended to sub"
log none
print "no log"
)LMP";
  for (const std::string echo : {"log", "both"}) {
    const fs::path l = dir / ("lmp-" + echo), k = dir / ("kdem-" + echo);
    fs::create_directories(l);
    fs::create_directories(k);
    write_text(l / "in.script", script);
    const CommandResult r = run_command(
        std::string("'") + KDEM_LMP + "' -in in.script -log main.log -screen screen.txt -echo " + echo, l);
    ASSERT_EQ(r.exit_code, 0) << r.output << read_text(l / "screen.txt");
    std::ostringstream screen;
    kdem::lammps::ScriptOutput output(screen, k);
    output.open_log("main.log", false);
    Interpreter interpreter(
        output, [](const Command& c) { ADD_FAILURE() << "unexpected command " << c.words[0]; }, no_thermo);
    interpreter.set_echo(echo, "-echo");
    interpreter.run_file(l / "in.script");
    EXPECT_EQ(screen.str(), without_lammps_lines(read_text(l / "screen.txt"))) << echo;
    EXPECT_EQ(read_text(k / "main.log"), without_lammps_lines(read_text(l / "main.log"))) << echo;
    EXPECT_EQ(read_text(k / "sub.log"), read_text(l / "sub.log")) << echo;
    EXPECT_EQ(read_text(k / "f.txt"), read_text(l / "f.txt")) << echo;
    EXPECT_EQ(read_text(k / "f.txt"), "to file\nappended\n");
  }
  // A dry output (the checks before a run) writes no file.
  const fs::path dry = dir / "dry";
  fs::create_directories(dry);
  std::ostringstream screen;
  kdem::lammps::ScriptOutput output(screen, dry, true);
  output.open_log("main.log", false);
  Interpreter interpreter(
      output, [](const Command&) {}, no_thermo);
  interpreter.run_file(dir / "lmp-log" / "in.script");
  EXPECT_TRUE(fs::is_empty(dry));
}

TEST(LammpsInput, ErrorsNameTheFileTheLineAndWhat) {
  const fs::path dir = scratch_dir() / "lammps-errors";
  fs::create_directories(dir);
  const auto error_of = [&](const std::string& script) {
    write_text(dir / "in.bad", script);
    std::ostringstream screen;
    Interpreter interpreter(
        screen,
        [](const Command& c) { throw kdem::InputError(c.where() + ": " + c.words[0] + " is not supported"); },
        no_thermo);
    try {
      interpreter.run_file(dir / "in.bad");
    } catch (const kdem::InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string file = (dir / "in.bad").string();
  EXPECT_EQ(error_of("print ok\n\nprint \"${nothing}\"\n"),
            file + ":3: substitution for the undefined variable nothing");
  EXPECT_EQ(error_of("variable a equal 1\nfix 1 all nve/sphere &\n  disc\n"),
            file + ":2: fix is not supported");
  EXPECT_EQ(error_of("variable a equal 1/0\nprint $a\n"), file + ":2: formula '1/0': divide by 0");
  EXPECT_EQ(error_of("print ok\nif \"ke < 1\" then \"print no\"\n"), file + ":2: no thermo keyword ke here");
  EXPECT_NE(error_of("jump SELF nowhere\n").find("label nowhere"), std::string::npos);
  EXPECT_EQ(error_of("print ok\ninclude in.missing\n"),
            file + ":2: include in.missing: cannot read the file");
  EXPECT_EQ(error_of("jump in.missing top\n"), file + ":1: jump in.missing: cannot read the file");
  for (const char* format :
       {"%s", "%5g", "%d", "%.3q", "%n"})  // as lmp refuses them; %s once reached snprintf
    EXPECT_NE(error_of(std::string("print \"$(1.5:") + format + ")\"\n")
                  .find("incorrect conversion in format string"),
              std::string::npos)
        << format;
  write_text(dir / "in.part", "print ok\nfix 1 all nve/sphere\n");
  EXPECT_EQ(error_of("print ok\ninclude " + (dir / "in.part").string() + "\n"),
            file + ":2: include " + (dir / "in.part").string() + ": " + (dir / "in.part").string() +
                ":2: fix is not supported");
  for (const char* loop : {"three", "0", "5 2", "1 two", "pad"})
    EXPECT_NE(
        error_of(std::string("variable n loop ") + loop + "\n").find(file + ":1: variable n loop takes N"),
        std::string::npos)
        << loop;
  EXPECT_NE(error_of("print $(ternary(1,2,3))\n").find("ternary() is not a function"), std::string::npos);
  EXPECT_NE(error_of("variable a atom x\n").find(file + ":1: variable style 'atom'"), std::string::npos);
  EXPECT_NE(
      error_of("variable a world 1 2\n").find(file + ":1: variable a world has 2 value(s), one for each"),
      std::string::npos);
  EXPECT_NE(error_of("partition maybe 1 print hi\n").find(file + ":1: partition takes yes or no"),
            std::string::npos);
  EXPECT_NE(error_of("partition yes 0 print hi\n").find(file + ":1: partition 0: partitions count from 1"),
            std::string::npos);
  EXPECT_NE(error_of("print \"unclosed\n").find(file + ":1: a \" quote is not closed"), std::string::npos);
  EXPECT_EQ(error_of("echo loud\n"), file + ":1: echo takes none, screen, log or both, not 'loud'");
  EXPECT_EQ(error_of("log a.log again\n"), file + ":1: log takes a file (then append, if wanted) or none");
  EXPECT_EQ(error_of("print hi screen maybe\n"), file + ":1: print screen takes yes or no, not 'maybe'");
  EXPECT_EQ(error_of("print hi file\n"), file + ":1: print's keyword file needs its value");
  EXPECT_NE(error_of("print hi loud yes\n").find(file + ":1: print keyword 'loud' is not one kdem reads"),
            std::string::npos);
  EXPECT_NE(error_of("log /proc/no/such/dir/x.log\n").find(file + ":1: log /proc/no/such/dir/x.log: cannot"),
            std::string::npos);
}

}  // namespace
