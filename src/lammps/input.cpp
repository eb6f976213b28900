// LAMMPS' input loop (input.cpp semantics): continuation, comments, quotes,
// substitution outside quotes, and the language's own commands; the rest goes
// to the caller's handler.
#include <cctype>
#include <cstdio>
#include <fstream>
#include <utility>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"

namespace kdem::lammps {

namespace {

// The text of a line before a '#' that is outside quotes.
std::string strip_comment(const std::string& line) {
  char quote = 0;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quote) {
      if (c == quote) quote = 0;
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '#') {
      return line.substr(0, i);
    }
  }
  return line;
}

// The words of a line; a quoted word is one word, its quotes removed.
std::vector<std::string> split_words(const std::string& line, const std::string& where) {
  std::vector<std::string> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i >= line.size()) break;
    if (line[i] == '"' || line[i] == '\'') {
      const std::size_t close = line.find(line[i], i + 1);
      if (close == std::string::npos)
        throw InputError(where + ": a " + std::string(1, line[i]) + " quote is not closed");
      words.push_back(line.substr(i + 1, close - i - 1));
      i = close + 1;
      continue;
    }
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    words.push_back(line.substr(start, i - start));
  }
  return words;
}

// The script's command lines: `&` at the end of a line joins the next to it.
std::vector<std::pair<int, std::string>> read_lines(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw InputError(file.string() + ": cannot read the script");
  std::vector<std::pair<int, std::string>> lines;
  std::string line, joined;
  int number = 0, first = 0;
  while (std::getline(in, line)) {
    ++number;
    if (joined.empty()) first = number;
    const std::size_t last = line.find_last_not_of(" \t\r");
    if (last != std::string::npos && line[last] == '&') {
      joined += line.substr(0, last);
      continue;
    }
    lines.emplace_back(first, joined + line);
    joined.clear();
  }
  if (!joined.empty()) lines.emplace_back(first, joined);
  return lines;
}

std::string format_number(double value, const char* format) {
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, format, value);
  return buffer;
}

}  // namespace

const std::set<std::string>& Interpreter::language_commands() {
  static const std::set<std::string> commands = {"variable", "next",  "label",  "jump",
                                                 "if",       "print", "include"};
  return commands;
}

void Interpreter::check_commands(const std::filesystem::path& script, const std::set<std::string>& known) {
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
    if (words[0] == "include" && words.size() == 2 && words[1].find('$') == std::string::npos)
      check_commands(words[1], known);
  }
}

Interpreter::Interpreter(std::ostream& screen, Handler handler, ThermoKeyword thermo)
    : screen_(screen), handler_(std::move(handler)), thermo_(std::move(thermo)) {}

void Interpreter::define_command_line_variable(const std::string& name,
                                               const std::vector<std::string>& values) {
  if (values.empty()) throw InputError("-var " + name + ": give at least one value");
  Variable v;
  v.style = Variable::Style::Index;
  v.values = values;
  variables_[name] = v;
  command_line_variables_.insert(name);
}

std::string Interpreter::value_of(const std::string& name, const Command& where) const {
  const auto it = variables_.find(name);
  if (it == variables_.end())
    throw InputError(where.where() + ": substitution for the undefined variable " + name);
  const Variable& v = it->second;
  switch (v.style) {
    case Variable::Style::Equal:
      return format_number(evaluate_formula(v.values.at(0), variables_, thermo_), "%.15g");
    case Variable::Style::Loop: {
      const std::string n = std::to_string(std::stol(v.values.at(0)) + v.position);
      return v.pad > static_cast<int>(n.size()) ? std::string(v.pad - n.size(), '0') + n : n;
    }
    case Variable::Style::Index:
      return v.values.at(static_cast<std::size_t>(v.position));
    default:
      return v.values.at(0);
  }
}

// $x, ${name} and $(formula[:format]) outside quotes, as LAMMPS' Input::substitute.
std::string Interpreter::substitute(const std::string& text, const Command& where) const {
  std::string out;
  char quote = 0;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quote || c != '$' || i + 1 >= text.size()) {
      if (quote && c == quote)
        quote = 0;
      else if (!quote && (c == '"' || c == '\''))
        quote = c;
      out += c;
      continue;
    }
    if (text[i + 1] == '{') {
      const std::size_t close = text.find('}', i + 2);
      if (close == std::string::npos) throw InputError(where.where() + ": a ${ is not closed");
      out += value_of(text.substr(i + 2, close - i - 2), where);
      i = close;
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
      out += format_number(evaluate_formula(formula, variables_, thermo_), format.c_str());
      i = close;
    } else {
      out += value_of(std::string(1, text[i + 1]), where);
      ++i;
    }
  }
  return out;
}

void Interpreter::run_file(const std::filesystem::path& script) {
  std::filesystem::path file = script;
  include_stack_.push_back(file.string());
  auto lines = read_lines(file);
  for (std::size_t k = 0; k < lines.size(); ++k) {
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

void Interpreter::run_line(const std::string& text, const std::string& file, int line) {
  Command command;
  command.file = file;
  command.line = line;
  const std::string stripped = strip_comment(text);
  command.words = split_words(substitute(stripped, command), command.where());
  if (command.words.empty()) return;
  if (!jump_label_.empty()) {  // skipping to the label of a jump
    if (command.words[0] == "label" && command.words.size() > 1 && command.words[1] == jump_label_)
      jump_label_.clear();
    return;
  }
  run_command(command);
}

void Interpreter::run_command(const Command& command) {
  const std::string& name = command.words[0];
  const auto& w = command.words;
  if (name == "variable") return define_variable(command);
  if (name == "next") return next_variables(command);
  if (name == "label") return;
  if (name == "if") return if_command(command);
  if (name == "print") {
    if (w.size() < 2) throw InputError(command.where() + ": print needs its text");
    screen_ << substitute(w[1], command) << "\n";
    return;
  }
  if (name == "include") {
    if (w.size() != 2) throw InputError(command.where() + ": include takes one file");
    return run_file(w[1]);
  }
  if (name == "jump") {
    if (w.size() < 2 || w.size() > 3)
      throw InputError(command.where() + ": jump takes a file (or SELF) and a label");
    if (skip_next_jump_) {
      skip_next_jump_ = false;
      return;
    }
    jump_file_ = w[1] == "SELF" || w[1] == command.file ? "SELF" : w[1];
    jump_label_ = w.size() == 3 ? w[2] : "";
    return;
  }
  handler_(command);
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
  if (style == "index") {
    if (variables_.count(name)) return;  // LAMMPS keeps an index variable it has (-var ones included)
    v.style = Variable::Style::Index;
    v.values.assign(w.begin() + 3, w.end());
  } else if (style == "loop") {
    if (variables_.count(name)) return;
    v.style = Variable::Style::Loop;
    std::vector<std::string> args(w.begin() + 3, w.end());
    if (!args.empty() && args.back() == "pad") {
      args.pop_back();
      v.pad = static_cast<int>(args.back().size());
    }
    if (args.size() == 1) args.insert(args.begin(), "1");
    if (args.size() != 2)
      throw InputError(command.where() + ": variable " + name + " loop takes N or N1 N2 [pad]");
    v.values = args;
  } else if (style == "string" || style == "equal") {
    if (w.size() != 4)
      throw InputError(command.where() + ": variable " + name + " " + style +
                       " takes one word (quote a formula or text with spaces)");
    v.style = style == "string" ? Variable::Style::String : Variable::Style::Equal;
    v.values = {w[3]};
  } else {
    throw InputError(command.where() + ": variable style '" + style +
                     "' is not one kdem knows (index, loop, string, equal, delete)");
  }
  if (v.values.empty()) throw InputError(command.where() + ": variable " + name + " has no value");
  variables_[name] = v;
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
  bool chosen = evaluate_formula(substitute(w[1], command), variables_, thermo_) != 0.0;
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
      chosen = evaluate_formula(substitute(w[k + 1], command), variables_, thermo_) != 0.0;
      k += 2;
    }
  }
}

}  // namespace kdem::lammps
