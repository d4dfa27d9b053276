// Unit tests of the time-function expressions (core/src/expression.cpp): values and both time derivatives
// against closed forms written out here, against finite differences of the values, the grammar's
// precedence, every syntax error with its column, and evaluation without allocation.
//
// Tolerances. Closed forms: the test computes f, f', f'' by the chain rule written out by hand (other
// association, other formulas, e.g. tan' = 1/cos^2 where the code uses 1 + tan^2), so the two differ by
// rounding only, a few ulps of each term: |a - b| <= 1e-13 (|b| + 1e-2) (about 500 ulps; the 1e-2 floor for
// results that are near 0 by cancellation of O(1) terms). Finite differences of the value (an independent
// check of the closed forms themselves): 5-point stencils with step 1e-3 have truncation error
// h^4 |f^(5)| / 30 ~ 3e-14 |f^(5)| for f' and h^4 |f^(6)| / 90 for f'', rounding ~1e-16 |f| / h = 1e-13 |f|
// for f' and 1e-16 |f| / h^2 = 1e-10 |f| for f''; bounds 1e-9 and 1e-7 relative (x10 those for the
// O(10) higher derivatives of these functions).
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <new>
#include <numbers>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "stagger_core/expression.hpp"

// Allocation counter: every global operator new in this test binary goes through here (all the
// replaceable forms a library may call: plain, array, nothrow), counting only; the allocation itself is
// malloc's. Not under AddressSanitizer, which has its own operator new and free and reports a pair of
// ours and its (libzmq's threads call the nothrow form) as a mismatch: there the test is skipped.
#if defined(__SANITIZE_ADDRESS__)
#define STAGGER_COUNT_ALLOCATIONS 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define STAGGER_COUNT_ALLOCATIONS 0
#endif
#endif
#ifndef STAGGER_COUNT_ALLOCATIONS
#define STAGGER_COUNT_ALLOCATIONS 1
#endif
namespace {
std::atomic<long> g_allocations{0};
}  // namespace
#if STAGGER_COUNT_ALLOCATIONS
namespace {
void* counted_malloc(std::size_t size) noexcept {
  ++g_allocations;
  return std::malloc(size == 0 ? 1 : size);
}
}  // namespace
// GCC pairs the inlined free with the new-expression's operator new and warns; they are this file's own pair.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
__attribute__((noinline)) void* operator new(std::size_t size) {
  if (void* p = counted_malloc(size)) return p;
  throw std::bad_alloc();
}
__attribute__((noinline)) void* operator new[](std::size_t size) {
  if (void* p = counted_malloc(size)) return p;
  throw std::bad_alloc();
}
__attribute__((noinline)) void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return counted_malloc(size); }
__attribute__((noinline)) void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return counted_malloc(size); }
__attribute__((noinline)) void operator delete(void* p) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete[](void* p) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete(void* p, std::size_t) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
__attribute__((noinline)) void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
#pragma GCC diagnostic pop
#endif

namespace stagger::scene_model {
namespace {

bool close(double a, double b, double rtol, double floor) { return std::abs(a - b) <= rtol * (std::abs(b) + floor); }

constexpr double kClosedRel = 1e-13;
constexpr double kClosedFloor = 1e-2;

// The inner function every case composes with, so the chain rule is exercised: u = 0.3 t^2 + 0.1 t + 0.2,
// u' = 0.6 t + 0.1, u'' = 0.6 (u in [0.21, 0.6] for t in [0.1, 1]: inside every function's domain).
const std::string kU = "(0.3*t^2 + 0.1*t + 0.2)";
double u0(double t) { return 0.3 * t * t + 0.1 * t + 0.2; }
double u1(double t) { return 0.6 * t + 0.1; }
constexpr double kU2 = 0.6;

struct ClosedForm {
  std::string name;
  std::string text;
  std::function<Taylor2(double)> ref;  // (f, f', f'') at t
};

// f(u(t)) from f(u), f'(u), f''(u): (f, f' u', f'' u'^2 + f' u'').
Taylor2 compose(double t, double f, double fp, double fpp) {
  return {f, fp * u1(t), fpp * u1(t) * u1(t) + fp * kU2};
}

std::vector<ClosedForm> closed_forms() {
  using std::cos, std::sin, std::sqrt, std::pow, std::exp, std::log;
  return {
      {"Sin", "sin" + kU, [](double t) { const double u = u0(t); return compose(t, sin(u), cos(u), -sin(u)); }},
      {"Cos", "cos" + kU, [](double t) { const double u = u0(t); return compose(t, cos(u), -sin(u), -cos(u)); }},
      {"Tan", "tan" + kU,
       [](double t) {
         const double u = u0(t), c = cos(u);
         return compose(t, std::tan(u), 1.0 / (c * c), 2.0 * sin(u) / (c * c * c));
       }},
      {"Asin", "asin" + kU,
       [](double t) { const double u = u0(t); return compose(t, std::asin(u), pow(1 - u * u, -0.5), u * pow(1 - u * u, -1.5)); }},
      {"Acos", "acos" + kU,
       [](double t) {
         const double u = u0(t);
         return compose(t, std::acos(u), -pow(1 - u * u, -0.5), -u * pow(1 - u * u, -1.5));
       }},
      {"Atan", "atan" + kU,
       [](double t) { const double u = u0(t); return compose(t, std::atan(u), 1 / (1 + u * u), -2 * u / pow(1 + u * u, 2)); }},
      {"Sinh", "sinh" + kU, [](double t) { const double u = u0(t); return compose(t, std::sinh(u), std::cosh(u), std::sinh(u)); }},
      {"Cosh", "cosh" + kU, [](double t) { const double u = u0(t); return compose(t, std::cosh(u), std::sinh(u), std::cosh(u)); }},
      {"Tanh", "tanh" + kU,
       [](double t) {
         const double u = u0(t), ch = std::cosh(u);
         return compose(t, std::tanh(u), 1 / (ch * ch), -2 * std::sinh(u) / (ch * ch * ch));
       }},
      {"Exp", "exp" + kU, [](double t) { const double u = u0(t); return compose(t, exp(u), exp(u), exp(u)); }},
      {"Log", "log" + kU, [](double t) { const double u = u0(t); return compose(t, log(u), 1 / u, -1 / (u * u)); }},
      {"Sqrt", "sqrt" + kU,
       [](double t) { const double u = u0(t); return compose(t, sqrt(u), 0.5 * pow(u, -0.5), -0.25 * pow(u, -1.5)); }},
      {"AbsOfNegative", "abs(-" + kU + ")", [](double t) { return compose(t, u0(t), 1.0, 0.0); }},
      {"PowConstant", "pow(" + kU + ", 2.5)",
       [](double t) { const double u = u0(t); return compose(t, pow(u, 2.5), 2.5 * pow(u, 1.5), 3.75 * pow(u, 0.5)); }},
      {"CaretNegativeInteger", kU + "^-3",
       [](double t) { const double u = u0(t); return compose(t, pow(u, -3), -3 * pow(u, -4), 12 * pow(u, -5)); }},
      {"CaretSquare", kU + "^2", [](double t) { const double u = u0(t); return compose(t, u * u, 2 * u, 2.0); }},
      {"PowVariableExponent", "pow(" + kU + ", t)",  // u^t = exp(t log u)
       [](double t) {
         const double u = u0(t), up = u1(t), lg = log(u);
         const double w1 = lg + t * up / u;                                   // d/dt (t log u)
         const double w2 = 2 * up / u + t * (kU2 * u - up * up) / (u * u);   // d2/dt2 (t log u)
         const double f = pow(u, t);
         return Taylor2{f, f * w1, f * (w2 + w1 * w1)};
       }},
      {"Atan2", "atan2(" + kU + ", cos(t))",  // y = u, x = cos t
       [](double t) {
         const double y = u0(t), yp = u1(t), ypp = kU2, x = cos(t), xp = -sin(t), xpp = -cos(t);
         const double r = x * x + y * y;
         const double n = x * yp - y * xp, np = x * ypp - y * xpp, rp = 2 * (x * xp + y * yp);
         return Taylor2{std::atan2(y, x), n / r, (np * r - n * rp) / (r * r)};
       }},
      {"Quotient", "sin(t) / " + kU,
       [](double t) {
         const double a = sin(t), ap = cos(t), app = -sin(t), b = u0(t), bp = u1(t), bpp = kU2;
         return Taylor2{a / b, (ap * b - a * bp) / (b * b), app / b - 2 * ap * bp / (b * b) - a * bpp / (b * b) + 2 * a * bp * bp / (b * b * b)};
       }},
      {"ProductAndUnaryMinus", "-t * exp(t) + pi - e",
       [](double t) {
         return Taylor2{-t * exp(t) + std::numbers::pi - std::numbers::e, -(1 + t) * exp(t), -(2 + t) * exp(t)};
       }},
      {"MinPicksTheSmaller", "min(sin(t), " + kU + ")",  // sin t and u cross near t = 0.245, between the sample times
       [](double t) {
         const double s = sin(t), u = u0(t);
         return s < u ? Taylor2{s, cos(t), -s} : Taylor2{u, u1(t), kU2};
       }},
      {"MaxPicksTheLarger", "max(sin(t), " + kU + ")",
       [](double t) {
         const double s = sin(t), u = u0(t);
         return s > u ? Taylor2{s, cos(t), -s} : Taylor2{u, u1(t), kU2};
       }},
      {"AsinOfSine", "asin(0.1*sin(10*t))",  // the driver: f' = u'/sqrt(1-u^2), f'' = u''/sqrt(1-u^2) + u u'^2/(1-u^2)^1.5
       [](double t) {
         const double u = 0.1 * sin(10 * t), up = cos(10 * t), upp = -10 * sin(10 * t), w = 1 - u * u;
         return Taylor2{std::asin(u), up / sqrt(w), upp / sqrt(w) + u * up * up / pow(w, 1.5)};
       }},
  };
}

void PrintTo(const ClosedForm& c, std::ostream* os) { *os << c.name; }

class ExpressionClosedForms : public ::testing::TestWithParam<ClosedForm> {
 protected:
  static constexpr double kTimes[] = {0.1, 0.35, 0.6, 0.85, 1.0};
};

TEST_P(ExpressionClosedForms, ValueAndBothDerivativesMatch) {
  // Reference: the closed form of the case (see the file comment for the tolerance).
  const ClosedForm& c = GetParam();
  const Expression f = Expression::parse(c.text);
  EXPECT_TRUE(f.depends_on_t());
  for (double t : kTimes) {
    const Taylor2 got = f.eval(t), ref = c.ref(t);
    EXPECT_TRUE(close(got.value, ref.value, kClosedRel, kClosedFloor)) << c.text << " t=" << t << ": " << got.value << " vs " << ref.value;
    EXPECT_TRUE(close(got.d1, ref.d1, kClosedRel, kClosedFloor)) << c.text << " t=" << t << ": f' " << got.d1 << " vs " << ref.d1;
    EXPECT_TRUE(close(got.d2, ref.d2, kClosedRel, kClosedFloor)) << c.text << " t=" << t << ": f'' " << got.d2 << " vs " << ref.d2;
  }
}

TEST_P(ExpressionClosedForms, DerivativesMatchFiniteDifferencesOfTheValue) {
  // Reference: 5-point central differences of eval(t).value (file comment: bounds 1e-9 and 1e-7 relative).
  const ClosedForm& c = GetParam();
  const Expression f = Expression::parse(c.text);
  const double h = 1e-3;
  for (double t : kTimes) {
    auto v = [&](double s) { return f.eval(s).value; };
    const double d1 = (-v(t + 2 * h) + 8 * v(t + h) - 8 * v(t - h) + v(t - 2 * h)) / (12 * h);
    const double d2 = (-v(t + 2 * h) + 16 * v(t + h) - 30 * v(t) + 16 * v(t - h) - v(t - 2 * h)) / (12 * h * h);
    const Taylor2 got = f.eval(t);
    EXPECT_TRUE(close(got.d1, d1, 1e-9, 1.0)) << c.text << " t=" << t << ": f' " << got.d1 << " fd " << d1;
    EXPECT_TRUE(close(got.d2, d2, 1e-7, 1.0)) << c.text << " t=" << t << ": f'' " << got.d2 << " fd " << d2;
  }
}

INSTANTIATE_TEST_SUITE_P(EveryFunction, ExpressionClosedForms, ::testing::ValuesIn(closed_forms()),
                         [](const ::testing::TestParamInfo<ClosedForm>& p) { return p.param.name; });

TEST(ExpressionGrammar, PrecedenceAssociativityAndNumbers) {
  // Reference: the grammar in expression.hpp; values exact in binary (or std:: functions of the same argument).
  struct Case {
    const char* text;
    double value;
  };
  const Case cases[] = {
      {"2^3^2", 512.0},        {"-2^2", -4.0},        {"2^-1", 0.5},          {"(-2)^2", 4.0},
      {"1 - 2 - 3", -4.0},     {"8 / 4 / 2", 1.0},    {"2 * 3 + 4 * 5", 26.0}, {"2 * (3 + 4) * 5", 70.0},
      {"--3", 3.0},            {"+3 - -1", 4.0},      {"1e-3", 1e-3},         {".5", 0.5},
      {"2.5E+1", 25.0},        {"3.", 3.0},           {"pi", std::numbers::pi}, {"e", std::numbers::e},
      {"sin(1)", std::sin(1.0)},  {"\tmax( 1 , 2 )  ", 2.0}, {"atan2(1, -1)", std::atan2(1.0, -1.0)},
      {"abs(-2.5)", 2.5},      {"min(3, -3)", -3.0},  {"pow(2, 10)", 1024.0}, {"sqrt(16)", 4.0},
  };
  for (const Case& c : cases) {
    const Expression f = Expression::parse(c.text);
    EXPECT_EQ(f.eval(0.7).value, c.value) << c.text;  // exact: constants fold with the same arithmetic
    EXPECT_FALSE(f.depends_on_t()) << c.text;
    EXPECT_EQ(f.eval(0.7).d1, 0.0) << c.text;
    EXPECT_EQ(f.eval(0.7).d2, 0.0) << c.text;
  }
  // t is the variable; "0*t" still depends on t (no symbolic simplification), its derivatives are 0.
  const Expression zero = Expression::parse("0*t");
  EXPECT_TRUE(zero.depends_on_t());
  EXPECT_EQ(zero.eval(3.0).d1, 0.0);
  EXPECT_EQ(Expression::parse("t").eval(1.25).value, 1.25);
  EXPECT_EQ(Expression::parse("t").eval(1.25).d1, 1.0);
}

TEST(ExpressionDomains, KinksAndTiesAsDocumented) {
  // Reference: expression.hpp: abs at 0 is exact where the argument's slope is 0 (|t^2 - 0| = t^2: f'' = 2),
  // NaN where it crosses; min and max at a tie take the right-hand branch (t vs 2t at t = 0: slopes 1 and 2).
  const Taylor2 crossing = Expression::parse("abs(t)").eval(0.0);
  EXPECT_EQ(crossing.value, 0.0);
  EXPECT_TRUE(std::isnan(crossing.d1));
  const Taylor2 touching = Expression::parse("abs(-t^2)").eval(0.0);
  EXPECT_EQ(touching.d1, 0.0);
  EXPECT_EQ(touching.d2, 2.0);
  const Taylor2 lo = Expression::parse("min(t, 2*t)").eval(0.0), hi = Expression::parse("max(2*t, t)").eval(0.0);
  EXPECT_EQ(lo.d1, 1.0);
  EXPECT_EQ(hi.d1, 2.0);
  // Outside a domain IEEE arithmetic answers: log(-1) is NaN, the derivative of sqrt at 0 is inf.
  EXPECT_TRUE(std::isnan(Expression::parse("log(t - 2)").eval(1.0).value));
  EXPECT_TRUE(std::isinf(Expression::parse("sqrt(t)").eval(0.0).d1));
}

struct BadText {
  std::string text;
  int column;
  std::string says;
};

TEST(ExpressionErrors, NameTheColumnAndWhatIsWrong) {
  // Reference: the column (1-based) of the offending token, counted by hand in each text.
  std::string nested_parens = std::string(300, '(') + "t" + std::string(300, ')');
  std::string deep_stack = "t";
  for (int i = 0; i < 70; ++i) deep_stack = "t+(" + deep_stack + ")";
  const BadText cases[] = {
      {"0.1 * sni(t)", 7, "unknown function 'sni'"},
      {"", 1, "empty expression"},
      {"   ", 4, "empty expression"},
      {"sin(t", 6, "expected ',' or ')' in the arguments of 'sin', got the end"},
      {"1 + ", 5, "expected an operand, got the end"},
      {"2t", 2, "expected an operator or the end, got 't'"},
      {"2e", 2, "expected an operator or the end, got 'e'"},
      {"x + 1", 1, "unknown name 'x'"},
      {"atan2(t)", 1, "function 'atan2' takes 2 arguments, got 1"},
      {"1 + sin(t, 1)", 5, "function 'sin' takes 1 argument, got 2"},
      {"min(1, 2, 3)", 1, "function 'min' takes 2 arguments, got 3"},
      {"sin + 1", 1, "'sin' is a function: write sin(...)"},
      {"(1 + 2", 7, "expected ')' or an operator, got the end"},
      {"1 + 2)", 6, "unmatched ')'"},
      {"1e999", 1, "number '1e999' is out of range"},
      {"3 $ 4", 3, "expected an operator or the end, got '$'"},
      {". + 1", 1, "a number needs a digit"},
      {"1 ** 2", 4, "expected an operand, got '*'"},
      {"sin()", 5, "expected an operand, got ')'"},
      {"t \xC3\xA9", 3, "expected an operator or the end, got byte 195"},
      {nested_parens, 201, "too deeply nested (more than 200 levels)"},
      {deep_stack, 0, "more than 64 pending operands"},
  };
  for (const BadText& c : cases) {
    try {
      (void)Expression::parse(c.text);
      ADD_FAILURE() << "parsed: '" << c.text << "'";
    } catch (const ExpressionError& e) {
      if (c.column > 0) {
        EXPECT_EQ(e.column(), c.column) << c.text << ": " << e.what();
      }
      EXPECT_NE(e.detail().find(c.says), std::string::npos) << c.text << ": " << e.what();
      EXPECT_EQ(std::string(e.what()), "column " + std::to_string(e.column()) + ": " + e.detail());
    }
  }
}

TEST(ExpressionErrors, SceneFieldErrorNamesThePathAndTheColumn) {
  // Reference: the brief's example message, field path first.
  const FieldPath path = FieldPath{}.child("constraints", 2).child("driven_angle").child("expression");
  try {
    (void)parse_expression("0.1 * sni(t)", path);
    ADD_FAILURE() << "parsed";
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()), "constraints[2].driven_angle.expression: column 7: unknown function 'sni'");
    EXPECT_EQ(e.path().str(), "constraints[2].driven_angle.expression");
  }
  // An unset (empty) field is the constant 0.
  const Expression unset = parse_expression("", path);
  EXPECT_FALSE(unset.depends_on_t());
  EXPECT_EQ(unset.eval(1.0).value, 0.0);
}

TEST(ExpressionEval, DoesNotAllocateAndCostsLittle) {
  // Reference: the global operator new of this binary counts every allocation; eval must make none. The
  // time per evaluation is printed (measured, not asserted: the machine is shared).
  if (!STAGGER_COUNT_ALLOCATIONS) GTEST_SKIP() << "AddressSanitizer replaces operator new: the count runs in the release build";
  const Expression f = Expression::parse("asin(0.1*sin(10*t)) + 0.02*t^2 - exp(-t)*atan2(sin(t), 2 + cos(t))");
  constexpr int kEvals = 200000;
  double sink = 0.0;
  const long before = g_allocations;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < kEvals; ++i) {
    const Taylor2 r = f.eval(1e-5 * i);
    sink += r.value + r.d1 + r.d2;
  }
  const auto stop = std::chrono::steady_clock::now();
  EXPECT_EQ(g_allocations - before, 0) << "eval allocated";
  EXPECT_TRUE(std::isfinite(sink));
  const double ns = std::chrono::duration<double, std::nano>(stop - start).count() / kEvals;
  std::printf("[ measured ] eval of a 9-function expression with both derivatives: %.0f ns\n", ns);
}

}  // namespace
}  // namespace stagger::scene_model
