// Time functions written as expressions ("asin(0.1 * sin(10 * t))"), with their first and second time
// derivatives exact: parsed once (at model build) into bytecode that evaluates in truncated-Taylor
// arithmetic, each value carrying (f, df/dt, d2f/dt2) (docs/decisions.md 35; docs/method.md 1.1).
//
// Grammar (whitespace between tokens is ignored):
//   expr    := term (('+' | '-') term)*
//   term    := unary (('*' | '/') unary)*
//   unary   := ('-' | '+') unary | power
//   power   := primary ('^' unary)?            right associative: 2^3^2 = 2^9; -2^2 = -4; 2^-1 = 0.5
//   primary := number | 't' | 'pi' | 'e' | name '(' expr (',' expr)* ')' | '(' expr ')'
//   number  := digits ['.' digits] [('e' | 'E') ['+' | '-'] digits]   (or '.' digits ...)
// Functions: sin cos tan asin acos atan sinh cosh tanh exp log sqrt abs (one argument), atan2(y, x),
// pow(x, y), min(a, b), max(a, b). Where a function or its derivatives are not defined the result is
// what IEEE arithmetic gives (NaN or inf): log, sqrt and x^y (y not a constant) need x > 0 for the
// derivatives, asin and acos |x| < 1, atan2 (y, x) != (0, 0), x^c (c a constant) x != 0 unless c is 0, 1
// or an integer >= 2. abs at 0: derivatives exact where the argument's first derivative is 0 there
// (|a2| t^2 / 2), NaN where it crosses 0. min and max at a tie: the branch that is smaller (larger)
// just after t (its derivatives compared in order), i.e. the right-hand derivatives.
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "stagger_core/scene_error.hpp"

namespace stagger::scene_model {

/// A value and its first two time derivatives (truncated Taylor coefficients times 0!, 1!, 2!).
struct Taylor2 {
  double value = 0.0;
  double d1 = 0.0;  // d/dt
  double d2 = 0.0;  // d2/dt2
};

/// A syntax error in an expression: the 1-based column (in bytes) of the offending token, and what is wrong.
class ExpressionError : public std::invalid_argument {
 public:
  ExpressionError(int column, const std::string& detail);
  int column() const { return column_; }
  const std::string& detail() const { return detail_; }

 private:
  int column_;
  std::string detail_;
};

/// A parsed time function f(t). Immutable after parse; eval is thread-safe and does not allocate.
class Expression {
 public:
  /// The deepest operand stack an expression may need (its right-nested depth); deeper is an error.
  static constexpr int kMaxStack = 64;

  /// Parses `text`; throws ExpressionError naming the column.
  static Expression parse(std::string_view text);

  /// (f(t), f'(t), f''(t)).
  Taylor2 eval(double t) const noexcept;
  /// True when the expression contains t (after constant folding: "0*t" still counts).
  bool depends_on_t() const { return depends_on_t_; }
  const std::string& text() const { return text_; }

  enum class Op : std::uint8_t {
    constant, time, neg, add, sub, mul, div, pow, pow_const, atan2, min, max,
    sin, cos, tan, asin, acos, atan, sinh, cosh, tanh, exp, log, sqrt, abs
  };
  struct Instruction {
    Op op;
    double constant;  // Op::constant: the value; Op::pow_const: the exponent
  };

 private:
  friend class ExpressionParser;
  std::vector<Instruction> code_;  // postfix
  std::string text_;
  bool depends_on_t_ = false;
};

/// Parses an expression field of a scene: an ExpressionError becomes a SceneError at `path`,
/// "column 7: unknown function 'sni'". An empty text is the constant 0 (an unset string field).
Expression parse_expression(const std::string& text, const FieldPath& path);

}  // namespace stagger::scene_model
