// Equal-style formulas (LAMMPS' variable.cpp semantics): precedence climbing
// over LAMMPS' precedence table, every binary operator left-associative.
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "kdem/errors.hpp"
#include "kdem/lammps_input.hpp"

namespace kdem::lammps {

namespace {

struct FormulaParser {
  const std::string& text;
  const std::map<std::string, Variable>& variables;
  const ThermoKeyword& thermo;
  std::size_t at = 0;

  [[noreturn]] void fail(const std::string& why) const { throw InputError("formula '" + text + "': " + why); }
  void skip_space() {
    while (at < text.size() && std::isspace(static_cast<unsigned char>(text[at]))) ++at;
  }
  bool take(const char* token) {
    skip_space();
    const std::string t(token);
    if (text.compare(at, t.size(), t) != 0) return false;
    at += t.size();
    return true;
  }

  // The binary operator at `at` and its precedence (0: none), not consumed.
  int peek_operator(std::string& op) {
    skip_space();
    static const char* const ops[] = {"||", "|^", "&&", "==", "!=", "<=", ">=", "<",
                                      ">",  "+",  "-",  "*",  "/",  "%",  "^"};
    static const int precedence[] = {1, 1, 2, 3, 3, 4, 4, 4, 4, 5, 5, 6, 6, 6, 7};
    for (std::size_t k = 0; k < sizeof ops / sizeof ops[0]; ++k)
      if (text.compare(at, std::string(ops[k]).size(), ops[k]) == 0) {
        op = ops[k];
        return precedence[k];
      }
    return 0;
  }

  double apply(const std::string& op, double a, double b) const {
    if (op == "+") return a + b;
    if (op == "-") return a - b;
    if (op == "*") return a * b;
    if (op == "/") {
      if (b == 0.0) fail("divide by 0");
      return a / b;
    }
    if (op == "%") {
      if (b == 0.0) fail("modulo by 0");
      return std::fmod(a, b);
    }
    if (op == "^") return b == 0.0 ? 1.0 : std::pow(a, b);
    if (op == "<") return a < b;
    if (op == "<=") return a <= b;
    if (op == ">") return a > b;
    if (op == ">=") return a >= b;
    if (op == "==") return a == b;
    if (op == "!=") return a != b;
    if (op == "&&") return a != 0.0 && b != 0.0;
    if (op == "||") return a != 0.0 || b != 0.0;
    return (a == 0.0) != (b == 0.0);  // |^
  }

  double expression(int min_precedence) {
    double value = unary();
    std::string op;
    for (int p = peek_operator(op); p > 0 && p >= min_precedence; p = peek_operator(op)) {
      at += op.size();
      value = apply(op, value, expression(p + 1));
    }
    return value;
  }

  double unary() {
    if (take("-")) return -unary();
    if (take("!")) return unary() == 0.0 ? 1.0 : 0.0;
    return primary();
  }

  std::string identifier() {
    skip_space();
    const std::size_t start = at;
    while (at < text.size() && (std::isalnum(static_cast<unsigned char>(text[at])) || text[at] == '_')) ++at;
    return text.substr(start, at - start);
  }

  double primary() {
    skip_space();
    if (at >= text.size()) fail("ends where a value is expected");
    if (take("(")) {
      const double v = expression(1);
      if (!take(")")) fail("a '(' is not closed");
      return v;
    }
    if (std::isdigit(static_cast<unsigned char>(text[at])) || text[at] == '.') {
      char* end = nullptr;
      const double v = std::strtod(text.c_str() + at, &end);
      at = static_cast<std::size_t>(end - text.c_str());
      return v;
    }
    const std::string name = identifier();
    if (name.empty()) fail("unexpected '" + text.substr(at, 1) + "' at character " + std::to_string(at + 1));
    if (take("(")) return function(name);
    if (name.rfind("v_", 0) == 0) return variable(name.substr(2));
    return thermo(name);
  }

  double variable(const std::string& name) {
    const auto it = variables.find(name);
    if (it == variables.end()) fail("v_" + name + " names no variable");
    const Variable& v = it->second;
    if (v.style == Variable::Style::Equal) return evaluate_formula(v.values.at(0), variables, thermo);
    if (v.style == Variable::Style::Loop) return static_cast<double>(std::stol(v.values.at(0)) + v.position);
    const std::string& s =
        v.values.at(static_cast<std::size_t>(v.style == Variable::Style::Index ? v.position : 0));
    char* end = nullptr;
    const double d = std::strtod(s.c_str(), &end);
    if (end == s.c_str() || *end != '\0') fail("v_" + name + " is '" + s + "', not a number");
    return d;
  }

  // count(GROUP[,REGION]) and mass(GROUP[,REGION]) take IDs, not values: the
  // caller evaluates them, as it does thermo keywords.
  double group_function(const std::string& name) {
    std::string call = name + "(" + identifier();
    if (take(",")) call += "," + identifier();
    if (!take(")")) fail(name + "( takes a group ID, then a region ID if wanted, then )");
    return thermo(call + ")");
  }

  double function(const std::string& name) {
    if (name == "count" || name == "mass") return group_function(name);
    std::vector<double> args{expression(1)};
    while (take(",")) args.push_back(expression(1));
    if (!take(")")) fail(name + "( is not closed");
    const auto want = [&](std::size_t n) {
      if (args.size() != n) fail(name + "() takes " + std::to_string(n) + " argument(s)");
    };
    if (name == "atan2") return want(2), std::atan2(args[0], args[1]);
    static const std::map<std::string, double (*)(double)> unary_functions = {
        {"exp", [](double v) { return std::exp(v); }},
        {"abs", [](double v) { return std::fabs(v); }},
        {"sin", [](double v) { return std::sin(v); }},
        {"cos", [](double v) { return std::cos(v); }},
        {"tan", [](double v) { return std::tan(v); }},
        {"asin", [](double v) { return std::asin(v); }},
        {"acos", [](double v) { return std::acos(v); }},
        {"atan", [](double v) { return std::atan(v); }},
        {"ceil", [](double v) { return std::ceil(v); }},
        {"floor", [](double v) { return std::floor(v); }},
        // LAMMPS rounds halves up, negative ones too: round(-2.5) is -2.
        {"round", [](double v) { return std::floor(v + 0.5); }}};
    const auto f = unary_functions.find(name);
    const bool logarithm = name == "sqrt" || name == "ln" || name == "log";
    // LAMMPS 29 Sep 2021 has no ternary(): a script with it fails there too.
    if (f == unary_functions.end() && !logarithm)
      fail(name +
           "() is not a function kdem knows (sqrt exp ln log abs sin cos tan asin acos atan atan2 ceil "
           "floor round; count() and mass() of a group)");
    want(1);
    const double x = args[0];
    if (name == "sqrt") return x < 0 ? fail("sqrt of a negative value"), 0.0 : std::sqrt(x);
    if (name == "ln") return x <= 0 ? fail("ln of a value <= 0"), 0.0 : std::log(x);
    if (name == "log") return x <= 0 ? fail("log of a value <= 0"), 0.0 : std::log10(x);
    return f->second(x);
  }
};

}  // namespace

double evaluate_formula(const std::string& formula, const std::map<std::string, Variable>& variables,
                        const ThermoKeyword& thermo) {
  FormulaParser parser{formula, variables, thermo};
  const double value = parser.expression(1);
  parser.skip_space();
  if (parser.at != formula.size())
    parser.fail("unexpected '" + formula.substr(parser.at) + "' after the value");
  return value;
}

}  // namespace kdem::lammps
