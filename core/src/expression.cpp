// Time-function expressions: a recursive-descent parser to postfix bytecode, and its evaluation in
// Taylor-2 arithmetic (value, d/dt, d2/dt2). See the header for the grammar.
#include "stagger_core/expression.hpp"

#include <charconv>
#include <cmath>
#include <numbers>
#include <string>

namespace stagger::scene_model {

ExpressionError::ExpressionError(int column, const std::string& detail)
    : std::invalid_argument("column " + std::to_string(column) + ": " + detail), column_(column), detail_(detail) {}

namespace {

using Op = Expression::Op;

// ---- Taylor-2 arithmetic: a = (a0, a1, a2) with a1 = da/dt, a2 = d2a/dt2 ----

Taylor2 mul(const Taylor2& a, const Taylor2& b) {
  return {a.value * b.value, a.d1 * b.value + a.value * b.d1, a.d2 * b.value + 2.0 * a.d1 * b.d1 + a.value * b.d2};
}

// c = a / b:  c b = a  =>  c1 = (a1 - c0 b1) / b0,  c2 = (a2 - 2 c1 b1 - c0 b2) / b0.
Taylor2 div(const Taylor2& a, const Taylor2& b) {
  const double c0 = a.value / b.value;
  const double c1 = (a.d1 - c0 * b.d1) / b.value;
  return {c0, c1, (a.d2 - 2.0 * c1 * b.d1 - c0 * b.d2) / b.value};
}

// f(a) by the chain rule from f(a0), f'(a0), f''(a0): (f, f' a1, f'' a1^2 + f' a2).
Taylor2 chain(const Taylor2& a, double f0, double f1, double f2) {
  return {f0, f1 * a.d1, f2 * a.d1 * a.d1 + f1 * a.d2};
}

// x^c for a constant c.
Taylor2 pow_const(const Taylor2& a, double c) {
  if (c == 0.0) return {std::pow(a.value, 0.0), 0.0, 0.0};
  if (c == 1.0) return a;
  if (c == 2.0) return mul(a, a);
  const double f1 = c * std::pow(a.value, c - 1.0);
  const double f2 = c * (c - 1.0) * std::pow(a.value, c - 2.0);
  return chain(a, std::pow(a.value, c), f1, f2);
}

// x^y = exp(y log x) for x > 0; the value by std::pow.
Taylor2 pow_general(const Taylor2& x, const Taylor2& y) {
  const double inv = 1.0 / x.value;
  const Taylor2 log_x = chain(x, std::log(x.value), inv, -inv * inv);
  const Taylor2 u = mul(y, log_x);
  const double c0 = std::pow(x.value, y.value);
  return {c0, c0 * u.d1, c0 * (u.d2 + u.d1 * u.d1)};
}

// atan2(y, x): d = (x y' - y x') / r2, r2 = x^2 + y^2; d' = (x y'' - y x'') / r2 - d r2' / r2.
Taylor2 atan2_t(const Taylor2& y, const Taylor2& x) {
  const double r2 = x.value * x.value + y.value * y.value;
  const double c1 = (x.value * y.d1 - y.value * x.d1) / r2;
  const double r2_d = 2.0 * (x.value * x.d1 + y.value * y.d1);
  return {std::atan2(y.value, x.value), c1, (x.value * y.d2 - y.value * x.d2) / r2 - c1 * r2_d / r2};
}

// a < b as functions just after t: by value, then by the derivatives.
bool below(const Taylor2& a, const Taylor2& b) {
  if (a.value != b.value) return a.value < b.value;
  if (a.d1 != b.d1) return a.d1 < b.d1;
  return a.d2 < b.d2;
}

Taylor2 abs_t(const Taylor2& a) {
  if (a.value > 0.0) return a;
  if (a.value < 0.0) return {-a.value, -a.d1, -a.d2};
  if (a.d1 != 0.0) return {0.0, std::nan(""), std::nan("")};  // crosses the kink: no derivative
  return {0.0, 0.0, std::abs(a.d2)};
}

Taylor2 unary(Op op, const Taylor2& a) {
  const double x = a.value;
  switch (op) {
    case Op::neg: return {-a.value, -a.d1, -a.d2};
    case Op::sin: return chain(a, std::sin(x), std::cos(x), -std::sin(x));
    case Op::cos: return chain(a, std::cos(x), -std::sin(x), -std::cos(x));
    case Op::tan: {
      const double tn = std::tan(x), sec2 = 1.0 + tn * tn;
      return chain(a, tn, sec2, 2.0 * tn * sec2);
    }
    case Op::asin: case Op::acos: {
      const double w = 1.0 - x * x, r = 1.0 / std::sqrt(w), s = op == Op::asin ? 1.0 : -1.0;
      return chain(a, op == Op::asin ? std::asin(x) : std::acos(x), s * r, s * x * r / w);
    }
    case Op::atan: {
      const double w = 1.0 + x * x;
      return chain(a, std::atan(x), 1.0 / w, -2.0 * x / (w * w));
    }
    case Op::sinh: return chain(a, std::sinh(x), std::cosh(x), std::sinh(x));
    case Op::cosh: return chain(a, std::cosh(x), std::sinh(x), std::cosh(x));
    case Op::tanh: {
      const double th = std::tanh(x), s = 1.0 - th * th;
      return chain(a, th, s, -2.0 * th * s);
    }
    case Op::exp: {
      const double ex = std::exp(x);
      return chain(a, ex, ex, ex);
    }
    case Op::log: {
      const double inv = 1.0 / x;
      return chain(a, std::log(x), inv, -inv * inv);
    }
    case Op::sqrt: {
      const double s = std::sqrt(x);
      return chain(a, s, 0.5 / s, -0.25 / (x * s));
    }
    case Op::abs: return abs_t(a);
    default: return {std::nan(""), std::nan(""), std::nan("")};  // not a unary op: unreachable
  }
}

Taylor2 binary(Op op, const Taylor2& a, const Taylor2& b) {
  switch (op) {
    case Op::add: return {a.value + b.value, a.d1 + b.d1, a.d2 + b.d2};
    case Op::sub: return {a.value - b.value, a.d1 - b.d1, a.d2 - b.d2};
    case Op::mul: return mul(a, b);
    case Op::div: return div(a, b);
    case Op::pow: return pow_general(a, b);
    case Op::atan2: return atan2_t(a, b);
    case Op::min: return below(b, a) ? b : a;
    case Op::max: return below(a, b) ? b : a;
    default: return {std::nan(""), std::nan(""), std::nan("")};  // not a binary op: unreachable
  }
}

bool is_binary(Op op) {
  switch (op) {
    case Op::add: case Op::sub: case Op::mul: case Op::div: case Op::pow: case Op::atan2: case Op::min: case Op::max:
      return true;
    default: return false;
  }
}

struct Function {
  const char* name;
  Op op;
  int arity;
};
constexpr Function kFunctions[] = {
    {"sin", Op::sin, 1},   {"cos", Op::cos, 1},   {"tan", Op::tan, 1},     {"asin", Op::asin, 1},
    {"acos", Op::acos, 1}, {"atan", Op::atan, 1}, {"atan2", Op::atan2, 2}, {"sinh", Op::sinh, 1},
    {"cosh", Op::cosh, 1}, {"tanh", Op::tanh, 1}, {"exp", Op::exp, 1},     {"log", Op::log, 1},
    {"sqrt", Op::sqrt, 1}, {"pow", Op::pow, 2},   {"abs", Op::abs, 1},     {"min", Op::min, 2},
    {"max", Op::max, 2}};

bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_name_start(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; }
bool is_name_char(char c) { return is_name_start(c) || is_digit(c); }

}  // namespace

// Recursive descent over the text, emitting postfix code; constant subexpressions are folded (with the
// same arithmetic as at run time) so that x^c sees its constant exponent.
class ExpressionParser {
 public:
  explicit ExpressionParser(std::string_view text) : text_(text) {}

  Expression run() {
    skip_space();
    if (pos_ == text_.size()) throw ExpressionError(column(), "empty expression");
    expr();
    skip_space();
    if (pos_ != text_.size()) {
      if (text_[pos_] == ')') throw ExpressionError(column(), "unmatched ')'");
      throw ExpressionError(column(), "expected an operator or the end, got " + shown());
    }
    out_.text_ = std::string(text_);
    return std::move(out_);
  }

 private:
  // What a parsed subexpression is: a constant (one Op::constant instruction) or not.
  struct Operand {
    bool constant;
    double value;
  };
  static constexpr Operand kVariable{false, 0.0};
  // Every recursion (parentheses, arguments, signs, exponents) passes through unary_op: its depth bounds the stack.
  static constexpr int kMaxNesting = 200;

  int column() const { return static_cast<int>(pos_) + 1; }
  void skip_space() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\t')) ++pos_;
  }
  bool take(char c) {
    skip_space();
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  std::string shown() const {
    if (pos_ >= text_.size()) return "the end";
    const char c = text_[pos_];
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) {
      return "byte " + std::to_string(static_cast<unsigned char>(c));
    }
    return "'" + std::string(1, c) + "'";
  }

  void push(Expression::Instruction instr, int stack_delta) {
    out_.code_.push_back(instr);
    depth_ += stack_delta;
    if (depth_ > Expression::kMaxStack) {
      throw ExpressionError(column(), "expression too deeply nested (more than " +
                                          std::to_string(Expression::kMaxStack) + " pending operands)");
    }
  }
  Operand constant(double value) {
    push({Op::constant, value}, 1);
    return {true, value};
  }
  // Applies op to the last one or two operands, folding constants.
  Operand apply(Op op, Operand a, Operand b = kVariable) {
    const bool binary_op = is_binary(op);
    if (a.constant && (!binary_op || b.constant)) {
      out_.code_.resize(out_.code_.size() - (binary_op ? 2 : 1));
      depth_ -= binary_op ? 2 : 1;
      const Taylor2 ta{a.value, 0.0, 0.0}, tb{b.value, 0.0, 0.0};
      return constant(binary_op ? binary(op, ta, tb).value : unary(op, ta).value);
    }
    if (op == Op::pow && b.constant) {  // x^c: the exponent leaves the stack, into the instruction
      out_.code_.pop_back();
      --depth_;
      push({Op::pow_const, b.value}, 0);
      return kVariable;
    }
    push({op, 0.0}, binary_op ? -1 : 0);
    return kVariable;
  }
  void enter() {
    if (++nesting_ > kMaxNesting) {
      throw ExpressionError(column(), "expression too deeply nested (more than " + std::to_string(kMaxNesting) + " levels)");
    }
  }

  Operand expr() {
    Operand left = term();
    for (;;) {
      if (take('+')) {
        left = apply(Op::add, left, term());
      } else if (take('-')) {
        left = apply(Op::sub, left, term());
      } else {
        return left;
      }
    }
  }
  Operand term() {
    Operand left = unary_op();
    for (;;) {
      if (take('*')) {
        left = apply(Op::mul, left, unary_op());
      } else if (take('/')) {
        left = apply(Op::div, left, unary_op());
      } else {
        return left;
      }
    }
  }
  Operand unary_op() {
    enter();
    Operand out = kVariable;
    if (take('-')) {
      out = apply(Op::neg, unary_op());
    } else if (take('+')) {
      out = unary_op();
    } else {
      out = power();
    }
    --nesting_;
    return out;
  }
  Operand power() {
    const Operand base = primary();
    if (!take('^')) return base;
    return apply(Op::pow, base, unary_op());
  }
  Operand primary() {
    skip_space();
    if (pos_ >= text_.size()) throw ExpressionError(column(), "expected an operand, got the end");
    const char c = text_[pos_];
    if (is_digit(c) || c == '.') return number();
    if (is_name_start(c)) return name();
    if (c == '(') {
      ++pos_;
      const Operand inner = expr();
      if (!take(')')) throw ExpressionError(column(), "expected ')' or an operator, got " + shown());
      return inner;
    }
    throw ExpressionError(column(), "expected an operand, got " + shown());
  }
  Operand number() {
    const std::size_t start = pos_;
    const int col = column();
    while (pos_ < text_.size() && is_digit(text_[pos_])) ++pos_;
    if (pos_ < text_.size() && text_[pos_] == '.') {
      ++pos_;
      while (pos_ < text_.size() && is_digit(text_[pos_])) ++pos_;
    }
    if (pos_ - start == 1 && text_[start] == '.') throw ExpressionError(col, "a number needs a digit");
    if (pos_ < text_.size() && (text_[pos_] == 'e' || text_[pos_] == 'E')) {
      std::size_t p = pos_ + 1;
      if (p < text_.size() && (text_[p] == '+' || text_[p] == '-')) ++p;
      if (p < text_.size() && is_digit(text_[p])) {  // an exponent; otherwise 'e' starts the next token
        while (p < text_.size() && is_digit(text_[p])) ++p;
        pos_ = p;
      }
    }
    double value = 0.0;
    const auto [end, ec] = std::from_chars(text_.data() + start, text_.data() + pos_, value);
    if (ec == std::errc::result_out_of_range || !std::isfinite(value)) {
      throw ExpressionError(col, "number '" + std::string(text_.substr(start, pos_ - start)) + "' is out of range");
    }
    if (ec != std::errc() || end != text_.data() + pos_) {
      throw ExpressionError(col, "malformed number '" + std::string(text_.substr(start, pos_ - start)) + "'");
    }
    return constant(value);
  }
  Operand name() {
    const std::size_t start = pos_;
    const int col = column();
    while (pos_ < text_.size() && is_name_char(text_[pos_])) ++pos_;
    const std::string word(text_.substr(start, pos_ - start));
    skip_space();
    const bool call = pos_ < text_.size() && text_[pos_] == '(';
    const Function* fn = nullptr;
    for (const Function& f : kFunctions) {
      if (word == f.name) fn = &f;
    }
    if (!call) {
      if (word == "t") {
        out_.depends_on_t_ = true;
        push({Op::time, 0.0}, 1);
        return kVariable;
      }
      if (word == "pi") return constant(std::numbers::pi);
      if (word == "e") return constant(std::numbers::e);
      if (fn != nullptr) throw ExpressionError(col, "'" + word + "' is a function: write " + word + "(...)");
      throw ExpressionError(col, "unknown name '" + word + "' (the variable is t; the constants pi and e)");
    }
    if (fn == nullptr) throw ExpressionError(col, "unknown function '" + word + "'");
    ++pos_;  // '('
    Operand args[2] = {kVariable, kVariable};
    int count = 0;
    do {
      const Operand arg = expr();
      if (count < 2) args[count] = arg;
      ++count;
    } while (take(','));
    if (!take(')')) throw ExpressionError(column(), "expected ',' or ')' in the arguments of '" + word + "', got " + shown());
    if (count != fn->arity) {
      throw ExpressionError(col, "function '" + word + "' takes " + std::to_string(fn->arity) + " argument" +
                                     (fn->arity == 1 ? "" : "s") + ", got " + std::to_string(count));
    }
    return fn->arity == 1 ? apply(fn->op, args[0]) : apply(fn->op, args[0], args[1]);
  }

  std::string_view text_;
  std::size_t pos_ = 0;
  int depth_ = 0;    // operands on the evaluation stack after the code so far
  int nesting_ = 0;  // recursion depth
  Expression out_;
};

Expression Expression::parse(std::string_view text) { return ExpressionParser(text).run(); }

Taylor2 Expression::eval(double t) const noexcept {
  std::array<Taylor2, kMaxStack> stack;
  int top = 0;  // number of operands on the stack; the parser guarantees <= kMaxStack and a valid program
  for (const Instruction& instr : code_) {
    switch (instr.op) {
      case Op::constant: stack[static_cast<std::size_t>(top++)] = {instr.constant, 0.0, 0.0}; break;
      case Op::time: stack[static_cast<std::size_t>(top++)] = {t, 1.0, 0.0}; break;
      case Op::pow_const: {
        Taylor2& a = stack[static_cast<std::size_t>(top - 1)];
        a = pow_const(a, instr.constant);
        break;
      }
      default:
        if (is_binary(instr.op)) {
          --top;
          Taylor2& a = stack[static_cast<std::size_t>(top - 1)];
          a = binary(instr.op, a, stack[static_cast<std::size_t>(top)]);
        } else {
          Taylor2& a = stack[static_cast<std::size_t>(top - 1)];
          a = unary(instr.op, a);
        }
    }
  }
  return stack[0];
}

Expression parse_expression(const std::string& text, const FieldPath& path) {
  try {
    return Expression::parse(text.empty() ? std::string_view("0") : std::string_view(text));
  } catch (const ExpressionError& e) {
    throw SceneError(path, e.what());
  }
}

}  // namespace stagger::scene_model
