// LAMMPS' input loop (input.cpp semantics): continuation, comments, quotes,
// substitution outside quotes, and the language's own commands; the rest goes
// to the caller's handler.
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <utility>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"

namespace kdem::lammps {

namespace {

// Where the quoted text that opens at line[i] (""", " or ') ends: just past its
// closing quote, or npos if it is not closed.
std::size_t quoted_end(const std::string& line, std::size_t i) {
  const bool triple = line.compare(i, 3, "\"\"\"") == 0;
  const std::string close = triple ? "\"\"\"" : std::string(1, line[i]);
  const std::size_t at = line.find(close, i + close.size());
  return at == std::string::npos ? at : at + close.size();
}

bool opens_quote(char c) { return c == '"' || c == '\''; }

// The text of a line before a '#' that is outside quotes.
std::string strip_comment(const std::string& line) {
  for (std::size_t i = 0; i < line.size(); ++i) {
    if (opens_quote(line[i])) {
      const std::size_t end = quoted_end(line, i);
      if (end == std::string::npos) return line;  // split_words names the open quote
      i = end - 1;
    } else if (line[i] == '#') {
      return line.substr(0, i);
    }
  }
  return line;
}

// The words of a line; a quoted word ("""...""" over several lines, "..." or
// '...') is one word, its quotes removed.
std::vector<std::string> split_words(const std::string& line, const std::string& where) {
  std::vector<std::string> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i >= line.size()) break;
    if (opens_quote(line[i])) {
      const std::size_t end = quoted_end(line, i);
      const std::size_t quote = line.compare(i, 3, "\"\"\"") == 0 ? 3 : 1;
      if (end == std::string::npos)
        throw InputError(where + ": a " + line.substr(i, quote) + " quote is not closed");
      words.push_back(line.substr(i + quote, end - i - 2 * quote));
      i = end;
      continue;
    }
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    words.push_back(line.substr(start, i - start));
  }
  return words;
}

std::size_t triple_quotes(const std::string& line) {
  std::size_t n = 0;
  for (std::size_t at = line.find("\"\"\""); at != std::string::npos; at = line.find("\"\"\"", at + 3)) ++n;
  return n;
}

// The script's command lines: `&` at the end of a line joins the next to it, and
// an open """ the lines up to its close (their line ends kept), as LAMMPS reads them.
std::vector<std::pair<int, std::string>> read_lines(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw InputError(file.string() + ": cannot read the script");
  std::vector<std::pair<int, std::string>> lines;
  std::string line, joined;
  int number = 0, first = 0;
  bool pending = false;
  while (std::getline(in, line)) {
    ++number;
    if (!pending) first = number;
    const std::size_t last = line.find_last_not_of(" \t\r");
    if (last != std::string::npos && line[last] == '&') {
      joined += line.substr(0, last);
      pending = true;
      continue;
    }
    joined += line;
    if (triple_quotes(joined) % 2 == 1) {
      joined += "\n";
      pending = true;
      continue;
    }
    lines.emplace_back(first, joined);
    joined.clear();
    pending = false;
  }
  if (pending) lines.emplace_back(first, joined);
  return lines;
}

// The length of the leading %[0-9 ]*.[0-9]+[efgEFG] of an immediate variable's
// format, 0 if it has none: LAMMPS' check ("Incorrect conversion in format
// string"), so that only one double conversion reaches snprintf; the text after
// it is printed as it stands.
std::size_t conversion_length(const std::string& format) {
  std::size_t k = 1;
  if (format.empty() || format[0] != '%') return 0;
  while (k < format.size() && k < 12 &&
         (std::isdigit(static_cast<unsigned char>(format[k])) || format[k] == ' '))
    ++k;
  if (k >= format.size() || format[k] != '.') return 0;
  const std::size_t digits = ++k;
  while (k < format.size() && k - digits < 3 && std::isdigit(static_cast<unsigned char>(format[k]))) ++k;
  if (k == digits || k >= format.size() || std::string("efgEFG").find(format[k]) == std::string::npos)
    return 0;
  return k + 1;
}

std::string format_number(double value, const char* format) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, format, value);
  return buffer;
}

// An error inside an included file, named from the include (where) too, unless
// it is already the including file's own (an include of itself: the nesting
// error names the chain).
std::string included_error(const InputError& e, const std::string& where, const std::string& including,
                           const std::string& included) {
  const std::string what = e.what();
  if (what.rfind(including + ":", 0) == 0) return what;
  return where + ": include " + included + ": " + what;
}

}  // namespace

const std::set<std::string>& Interpreter::language_commands() {
  static const std::set<std::string> commands = {"variable", "next",    "label", "jump", "if",
                                                 "print",    "include", "echo",  "log",  "partition"};
  return commands;
}

void Interpreter::check_commands(const std::filesystem::path& script, const std::set<std::string>& known) {
  std::set<std::string> checked;
  check_file(script, known, checked);
}

// Each file once: a script may include itself (a recursion that an `if` ends).
void Interpreter::check_file(const std::filesystem::path& script, const std::set<std::string>& known,
                             std::set<std::string>& checked) {
  if (!checked.insert(std::filesystem::absolute(script).lexically_normal().string()).second) return;
  const auto check = [&](const std::string& name, const std::string& where) {
    if (!language_commands().count(name) && !known.count(name))
      throw InputError(where + ": " + name +
                       " is not a command kdem lammps runs (docs/lammps.md lists them)");
  };
  for (const auto& [number, text] : read_lines(script)) {
    const std::string where = script.string() + ":" + std::to_string(number);
    std::vector<std::string> words;
    try {
      words = split_words(strip_comment(text), where);
    } catch (const InputError&) {
      continue;  // the run itself reports it, at this line
    }
    if (words.empty() || words[0].find('$') != std::string::npos) continue;
    check(words[0], where);
    if (words[0] == "if")
      for (std::size_t k = 3; k < words.size(); ++k) {
        if (words[k] == "elif") {
          ++k;
          continue;
        }
        if (words[k] == "else") continue;
        const auto branch = split_words(words[k], where);
        if (!branch.empty()) check(branch[0], where);
      }
    if (words[0] == "partition" && words.size() > 3 && words[3].find('$') == std::string::npos)
      check(words[3], where);
    // A file that cannot be read is the include's error when (if) it runs.
    if (words[0] == "include" && words.size() == 2 && words[1].find('$') == std::string::npos &&
        std::ifstream(words[1]))
      try {
        check_file(words[1], known, checked);
      } catch (const InputError& e) {
        throw InputError(included_error(e, where, script.string(), words[1]));
      }
  }
}

Interpreter::Interpreter(ScriptOutput& output, Handler handler, ThermoKeyword thermo)
    : output_(output), handler_(std::move(handler)), thermo_(std::move(thermo)) {}

Interpreter::Interpreter(std::ostream& screen, Handler handler, ThermoKeyword thermo)
    : own_output_(std::make_unique<ScriptOutput>(screen)),
      output_(*own_output_),
      handler_(std::move(handler)),
      thermo_(std::move(thermo)) {}

void Interpreter::set_echo(const std::string& style, const std::string& where) {
  if (style != "none" && style != "screen" && style != "log" && style != "both")
    throw InputError(where + ": echo takes none, screen, log or both, not '" + style + "'");
  echo_screen_ = style == "screen" || style == "both";
  echo_log_ = style == "log" || style == "both";
}

void Interpreter::echo_line(const std::string& text) const {
  if (echo_screen_ || echo_log_) output_.line(text, echo_screen_, echo_log_);
}

void Interpreter::define_command_line_variable(const std::string& name,
                                               const std::vector<std::string>& values) {
  if (values.empty()) throw InputError("-var " + name + ": give at least one value");
  Variable v;
  v.style = Variable::Style::Index;
  v.values = values;
  variables_[name] = v;
  command_line_variables_.insert(name);
}

// A formula's error (or the thermo keyword's) names the line that evaluates it.
double Interpreter::evaluate(const std::string& formula, const Command& where) const {
  try {
    return evaluate_formula(formula, variables_, thermo_);
  } catch (const InputError& e) {
    throw InputError(where.where() + ": " + e.what());
  }
}

std::string Interpreter::value_of(const std::string& name, const Command& where) const {
  const auto it = variables_.find(name);
  if (it == variables_.end())
    throw InputError(where.where() + ": substitution for the undefined variable " + name);
  const Variable& v = it->second;
  switch (v.style) {
    case Variable::Style::Equal:
      return format_number(evaluate(v.values.at(0), where), "%.15g");
    case Variable::Style::Loop: {
      const std::string n = std::to_string(std::stol(v.values.at(0)) + v.position);
      return v.pad > static_cast<int>(n.size()) ? std::string(v.pad - n.size(), '0') + n : n;
    }
    case Variable::Style::Index:
      return v.values.at(static_cast<std::size_t>(v.position));
    case Variable::Style::Internal:  // LAMMPS prints an internal variable's number as %.15g
      return format_number(std::strtod(v.values.at(0).c_str(), nullptr), "%.15g");
    default:
      return v.values.at(0);
  }
}

// $x, ${name} and $(formula[:format]) outside quotes, as LAMMPS' Input::substitute,
// which (echo) echoes the line after each substitution: the text substituted so
// far, then the rest as read.
std::string Interpreter::substitute(const std::string& text, const Command& where, bool echo) const {
  std::string out;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (opens_quote(c)) {  // quoted text is not substituted
      const std::size_t end = quoted_end(text, i);
      out += text.substr(i, end == std::string::npos ? std::string::npos : end - i);
      if (end == std::string::npos) break;
      i = end - 1;
      continue;
    }
    if (c != '$' || i + 1 >= text.size()) {
      out += c;
      continue;
    }
    if (text[i + 1] == '{') {
      const std::size_t close = text.find('}', i + 2);
      if (close == std::string::npos) throw InputError(where.where() + ": a ${ is not closed");
      out += value_of(text.substr(i + 2, close - i - 2), where);
      i = close;
      if (echo) echo_line(out + text.substr(i + 1));
    } else if (text[i + 1] == '(') {
      std::size_t close = i + 2;
      for (int depth = 1; close < text.size(); ++close) {
        depth += text[close] == '(' ? 1 : text[close] == ')' ? -1 : 0;
        if (depth == 0) break;
      }
      if (close >= text.size()) throw InputError(where.where() + ": a $( is not closed");
      std::string formula = text.substr(i + 2, close - i - 2), format = "%.20g";
      const std::size_t colon = formula.rfind(':');
      if (colon != std::string::npos && formula.find('%', colon) == colon + 1) {
        format = formula.substr(colon + 1);
        formula.resize(colon);
      }
      const std::size_t conversion = conversion_length(format);
      if (conversion == 0)
        throw InputError(where.where() + ": $(...:" + format +
                         "): incorrect conversion in format string (LAMMPS takes %[width].PRECISION "
                         "then e, f or g)");
      out += format_number(evaluate(formula, where), format.substr(0, conversion).c_str()) +
             format.substr(conversion);
      i = close;
      if (echo) echo_line(out + text.substr(i + 1));
    } else {
      out += value_of(std::string(1, text[i + 1]), where);
      ++i;
      if (echo) echo_line(out + text.substr(i + 1));
    }
  }
  return out;
}

void Interpreter::run_file(const std::filesystem::path& script) {
  std::filesystem::path file = script;
  include_stack_.push_back(file.string());
  auto lines = read_lines(file);
  for (std::size_t k = 0; k < lines.size(); ++k) {
    if (line_budget_ >= 0 && lines_run_++ >= line_budget_)
      throw LineLimitReached(file.string() + ":" + std::to_string(lines[k].first) + ": the script has run " +
                             std::to_string(line_budget_) + " lines, its limit (a jump that never ends?)");
    run_line(lines[k].second, file.string(), lines[k].first);
    if (!jump_file_.empty()) {  // a jump: read again from the top of the file it names
      file = jump_file_ == "SELF" ? file : std::filesystem::path(jump_file_);
      jump_file_.clear();
      include_stack_.back() = file.string();
      lines = read_lines(file);
      k = static_cast<std::size_t>(-1);
    }
  }
  if (!jump_label_.empty())
    throw InputError(file.string() + ": jump to the label " + jump_label_ + ", which the file does not have");
  include_stack_.pop_back();
}

// LAMMPS 20220106 keeps 16 scripts open at most (input.cpp, "Too many nested
// levels of input scripts"): an include past that, an unending include cycle
// among them, is refused the same way, naming the chain.
std::string Interpreter::nesting_error(const Command& command) const {
  std::string chain;
  for (const std::string& file : include_stack_) chain += (chain.empty() ? "" : " -> ") + file;
  return command.where() + ": include: too many nested levels of input scripts (" +
         std::to_string(kMaxNestedFiles) + ", LAMMPS' limit; an include that never ends?): " + chain +
         " -> " + command.words[1];
}

void Interpreter::run_line(const std::string& text, const std::string& file, int line) {
  Command command;
  command.file = file;
  command.line = line;
  const std::string stripped = strip_comment(text);
  // Skipping to the label of a jump: no substitution (as LAMMPS' parse: a variable
  // the skipped lines name may not exist now).
  const bool skipping = !jump_label_.empty();
  if (skipping) {
    command.words = split_words(stripped, command.where());
    if (!command.words.empty() && command.words[0] == "label" && command.words.size() > 1 &&
        command.words[1] == jump_label_)
      jump_label_.clear();
    return;
  }
  // LAMMPS echoes the line as read, then after each substitution.
  echo_line(text);
  command.text = substitute(stripped, command, true);
  command.words = split_words(command.text, command.where());
  if (!command.words.empty()) run_command(command);
}

void Interpreter::run_command(const Command& command) {
  const std::string& name = command.words[0];
  const auto& w = command.words;
  if (name == "variable") return define_variable(command);
  if (name == "next") return next_variables(command);
  if (name == "label") return;
  if (name == "if") return if_command(command);
  if (name == "print") return print_command(command);
  if (name == "log") return log_command(command);
  if (name == "partition") return partition_command(command);
  if (name == "echo") {
    if (w.size() != 2) throw InputError(command.where() + ": echo takes one of none, screen, log, both");
    return set_echo(w[1], command.where());
  }
  if (name == "include") {
    if (w.size() != 2) throw InputError(command.where() + ": include takes one file");
    if (include_stack_.size() >= kMaxNestedFiles) throw InputError(nesting_error(command));
    if (!std::ifstream(w[1]))
      throw InputError(command.where() + ": include " + w[1] + ": cannot read the file");
    try {
      return run_file(w[1]);
    } catch (const LineLimitReached&) {
      throw;
    } catch (const InputError& e) {
      throw InputError(included_error(e, command.where(), command.file, w[1]));
    }
  }
  if (name == "jump") {
    if (w.size() < 2 || w.size() > 3)
      throw InputError(command.where() + ": jump takes a file (or SELF) and a label");
    if (skip_next_jump_) {
      skip_next_jump_ = false;
      return;
    }
    jump_file_ = w[1] == "SELF" || w[1] == command.file ? "SELF" : w[1];
    if (jump_file_ != "SELF" && !std::ifstream(jump_file_))
      throw InputError(command.where() + ": jump " + w[1] + ": cannot read the file");
    jump_label_ = w.size() == 3 ? w[2] : "";
    return;
  }
  handler_(command);
}

// print TEXT [file F | append F] [screen yes|no] [universe yes|no], as LAMMPS'
// print: screen no keeps the text from the log too.
void Interpreter::print_command(const Command& command) {
  const auto& w = command.words;
  if (w.size() < 2) throw InputError(command.where() + ": print needs its text");
  std::string file;
  bool append = false, to_screen = true, to_universe = false;
  for (std::size_t k = 2; k < w.size(); k += 2) {
    const auto yes_no = [&] {
      if (w[k + 1] != "yes" && w[k + 1] != "no")
        throw InputError(command.where() + ": print " + w[k] + " takes yes or no, not '" + w[k + 1] + "'");
      return w[k + 1] == "yes";
    };
    if (k + 1 >= w.size())
      throw InputError(command.where() + ": print's keyword " + w[k] + " needs its value");
    if (w[k] == "file" || w[k] == "append") {
      file = w[k + 1];
      append = w[k] == "append";
    } else if (w[k] == "screen") {
      to_screen = yes_no();
    } else if (w[k] == "universe") {
      to_universe = yes_no();
    } else {
      throw InputError(command.where() + ": print keyword '" + w[k] +
                       "' is not one kdem reads (file, append, screen, universe; a text with spaces is "
                       "quoted)");
    }
  }
  const std::string text = substitute(w[1], command);
  if (!file.empty()) try {
      output_.write_file_line(file, text, append);
    } catch (const InputError& e) {
      throw InputError(command.where() + ": " + e.what());
    }
  output_.line(text, to_screen, to_screen);
  // One partition: LAMMPS' universe screen and log are the screen and the log, so
  // the text goes to each a second time, as lmp writes it.
  if (to_universe) output_.line(text);
}

// log FILE [append] | log none: the log from here on.
void Interpreter::log_command(const Command& command) {
  const auto& w = command.words;
  if (w.size() < 2 || w.size() > 3 || (w.size() == 3 && w[2] != "append"))
    throw InputError(command.where() + ": log takes a file (then append, if wanted) or none");
  try {
    if (w[1] == "none")
      output_.close_log();
    else
      output_.open_log(w[1], w.size() == 3);
  } catch (const InputError& e) {
    throw InputError(command.where() + ": " + e.what());
  }
}

void Interpreter::define_variable(const Command& command) {
  const auto& w = command.words;
  if (w.size() < 3) throw InputError(command.where() + ": variable needs a name and a style");
  const std::string& name = w[1];
  const std::string& style = w[2];
  if (style == "delete") {
    variables_.erase(name);
    return;
  }
  Variable v;
  // One partition: LAMMPS' universe and uloop are index and loop. Over several,
  // their values are dealt to the partitions as they ask, which kdem (one
  // partition after another) does not repeat.
  if ((style == "universe" || style == "uloop") && partitions_ > 1)
    throw InputError(command.where() + ": variable " + name + " " + style + " over " +
                     std::to_string(partitions_) +
                     " partitions: kdem runs the partitions one after another and does not deal out their "
                     "values; give one value per partition with a world variable");
  if (style == "world") {
    if (variables_.count(name)) return;  // LAMMPS keeps a world variable it has
    if (static_cast<int>(w.size()) - 3 != partitions_)
      throw InputError(command.where() + ": variable " + name + " world has " + std::to_string(w.size() - 3) +
                       " value(s), one for each of the " + std::to_string(partitions_) +
                       " partition(s) (-partition) is needed (LAMMPS: \"World variable count doesn't match # "
                       "of partitions\")");
    v.style = Variable::Style::String;  // the partition's value: next cannot step it, as in LAMMPS
    v.values = {w[3 + static_cast<std::size_t>(partition_)]};
  } else if (style == "index" || style == "universe") {
    if (variables_.count(name)) return;  // LAMMPS keeps an index variable it has (-var ones included)
    v.style = Variable::Style::Index;
    v.values.assign(w.begin() + 3, w.end());
  } else if (style == "loop" || style == "uloop") {
    if (variables_.count(name)) return;
    v.style = Variable::Style::Loop;
    std::vector<std::string> args(w.begin() + 3, w.end());
    const bool pad = !args.empty() && args.back() == "pad";
    if (pad) args.pop_back();
    const bool one = args.size() == 1;
    if (one) args.insert(args.begin(), "1");
    // As LAMMPS 20220106: integers, N >= 1, or N1 <= N2 with N2 >= 0 ("Illegal
    // variable command" otherwise); pad is the width of N (N2) as printed.
    const auto integer = [](const std::string& a) {
      const std::size_t sign = a.rfind('-', 0) == 0 ? 1 : 0;
      return a.size() > sign && a.size() <= 10 &&
             a.find_first_not_of("0123456789", sign) == std::string::npos;
    };
    if (args.size() != 2 || !integer(args[0]) || !integer(args[1]) || std::stol(args[1]) < (one ? 1 : 0) ||
        std::stol(args[0]) > std::stol(args[1]))
      throw InputError(command.where() + ": variable " + name +
                       " loop takes N (N >= 1) or N1 N2 (integers, N1 <= N2, N2 >= 0), then pad if wanted");
    if (pad) v.pad = static_cast<int>(std::to_string(std::stol(args[1])).size());
    v.values = args;
  } else if (style == "internal") {
    if (w.size() != 4)
      throw InputError(command.where() + ": variable " + name + " internal takes one number");
    char* end = nullptr;
    const double value = std::strtod(w[3].c_str(), &end);
    if (end == w[3].c_str() || *end != '\0')
      throw InputError(command.where() + ": variable " + name + " internal: '" + w[3] + "' is not a number");
    v.style = Variable::Style::Internal;
    v.values = {format_number(value, "%.17g")};
  } else if (style == "string" || style == "equal") {
    if (w.size() != 4)
      throw InputError(command.where() + ": variable " + name + " " + style +
                       " takes one word (quote a formula or text with spaces)");
    v.style = style == "string" ? Variable::Style::String : Variable::Style::Equal;
    v.values = {w[3]};
  } else {
    throw InputError(command.where() + ": variable style '" + style +
                     "' is not one kdem knows (index, loop, string, equal, internal, world, universe, uloop, "
                     "delete)");
  }
  if (v.values.empty()) throw InputError(command.where() + ": variable " + name + " has no value");
  variables_[name] = v;
}

void Interpreter::set_partition(int index, int count) {
  if (count < 1 || index < 0 || index >= count)
    throw InputError("partition " + std::to_string(index) + " of " + std::to_string(count) +
                     ": no such partition");
  partition_ = index;
  partitions_ = count;
}

// partition yes|no N COMMAND ...: the command where partition N (1-based: I,
// I*J, *J or I*) is (yes) or is not (no) this one, as LAMMPS' partition command.
void Interpreter::partition_command(const Command& command) {
  const auto& w = command.words;
  if (w.size() < 4 || (w[1] != "yes" && w[1] != "no"))
    throw InputError(command.where() +
                     ": partition takes yes or no, the partitions (N, I*J, *J, I*), a command");
  const std::string& range = w[2];
  const std::size_t star = range.find('*');
  const auto bound = [&](const std::string& text, long fallback) {
    if (text.empty()) return fallback;
    if (text.find_first_not_of("0123456789") != std::string::npos || text.size() > 9)
      throw InputError(command.where() + ": partition " + range + ": not a partition number or range");
    return std::stol(text);
  };
  const long lo = star == std::string::npos ? bound(range, 0) : bound(range.substr(0, star), 1);
  const long hi = star == std::string::npos ? lo : bound(range.substr(star + 1), partitions_);
  if (lo < 1) throw InputError(command.where() + ": partition " + range + ": partitions count from 1");
  const bool here = partition_ + 1 >= lo && partition_ + 1 <= hi;
  if (here != (w[1] == "yes")) return;
  // The rest of the line from its fourth word, as LAMMPS runs it: quotes and all.
  const char* blank = " \t\r\n\f";
  std::size_t at = 0;
  for (int k = 0; k < 3; ++k)
    at = command.text.find_first_of(blank, command.text.find_first_not_of(blank, at));
  run_line(command.text.substr(command.text.find_first_not_of(blank, at)), command.file, command.line);
}

void Interpreter::set_internal(const std::string& name, double value, const std::string& where) {
  const auto it = variables_.find(name);
  if (it == variables_.end() || it->second.style != Variable::Style::Internal)
    throw InputError(where + ": " + name + " is not an internal-style variable (variable " + name +
                     " internal 0.0 makes one)");
  it->second.values = {format_number(value, "%.17g")};
}

// `next A B ...`: every variable steps on; once one has run out, all of them are
// deleted and the next `jump` is skipped, which ends the loop.
void Interpreter::next_variables(const Command& command) {
  bool ended = false;
  for (std::size_t k = 1; k < command.words.size(); ++k) {
    const auto it = variables_.find(command.words[k]);
    if (it == variables_.end())
      throw InputError(command.where() + ": next of the undefined variable " + command.words[k]);
    Variable& v = it->second;
    if (v.style != Variable::Style::Index && v.style != Variable::Style::Loop)
      throw InputError(command.where() + ": next takes index and loop variables only");
    const long count = v.style == Variable::Style::Index
                           ? static_cast<long>(v.values.size())
                           : std::stol(v.values[1]) - std::stol(v.values[0]) + 1;
    if (++v.position >= count) ended = true;
  }
  if (!ended) return;
  for (std::size_t k = 1; k < command.words.size(); ++k) variables_.erase(command.words[k]);
  skip_next_jump_ = true;
}

// if COND then C1 C2 ... [elif COND C ...]... [else C ...]
void Interpreter::if_command(const Command& command) {
  const auto& w = command.words;
  if (w.size() < 4 || w[2] != "then")
    throw InputError(command.where() + ": if takes \"condition\" then commands ...");
  bool chosen = evaluate(substitute(w[1], command), command) != 0.0;
  std::size_t k = 3;
  while (k < w.size()) {
    std::vector<std::string> block;
    for (; k < w.size() && w[k] != "elif" && w[k] != "else"; ++k) block.push_back(w[k]);
    if (chosen) {
      for (const std::string& c : block) run_line(c, command.file, command.line);
      return;
    }
    if (k >= w.size()) return;
    if (w[k] == "else") {
      chosen = true;
      ++k;
    } else {
      if (k + 1 >= w.size()) throw InputError(command.where() + ": elif needs a condition");
      chosen = evaluate(substitute(w[k + 1], command), command) != 0.0;
      k += 2;
    }
  }
}

}  // namespace kdem::lammps
