"""double → sin, cos, exp, log, pow, atan, atan2, tanh without branches, so that LLVM vectorises the loops calling them.

numba's LLVM no longer links a vector math library (SVML), so `math.sin` in a
loop is a scalar libm call per point and the loop around it stays scalar.
The functions here are written the way vector math libraries are: reduce the
argument by arithmetic (Cody–Waite with exact products, the exponent taken
from the bits), evaluate a fixed polynomial, and choose quadrants, intervals
and signs by selects and bit operations rather than by `if`. A loop of them
over contiguous float64 arrays then compiles to 2-, 4- or 8-wide vector code.

Contract, one per function: `f(x)` is accurate to the stated ulp bound for
every x where `f_in_range(x)` is True; elsewhere it returns some double and
does nothing else (no exception, no undefined behaviour), and the caller must
use `math.f`. Where the whole domain is in range (NaN and ±inf included) the
predicate is a constant True that LLVM folds away. Each docstring states the
range and the bound: within 1 ulp of the exact value, so the result is the
correctly rounded double or a neighbour. Measured maxima over a million
arguments per range (bench/VECMATH.md): sin 0.77, cos 0.76, exp 0.83, log
0.81, pow 0.83, atan 0.75, atan2 0.83, tanh 0.84 ulp; tests/test_vecmath.py
checks the bounds against mpmath, edge arguments included.

The packet kernel these are made for (the kernel generator is to write it;
bench/vecmath_costs.py has four written out)::

    @njit(PACKET_SIGNATURE, error_model="numpy", boundscheck=False)   # fastmath: {"contract"} at most
    def packet(xs, ys, zs, f, fx, fy, fz, p):      # float64[::1] arrays: one packet of points
        outside = 0
        for i in range(xs.size):                   # one vector loop: no call, no branch
            x, y, z = xs[i], ys[i], zs[i]
            sx, cx = vecmath.sincos(x)
            ...                                    # F and ∇F from the fast values
            f[i], fx[i], fy[i], fz[i] = ...
            outside += 0 if vecmath.trig_in_range(x) & ... else 1   # an integer sum: vectorised too
        if outside:                                # rare: those points again, with libm
            for i in range(xs.size):
                if not (vecmath.trig_in_range(xs[i]) & ...):
                    f[i], fx[i], fy[i], fz[i] = surface(xs[i], ys[i], zs[i], p)   # the math.* kernel

The predicates are evaluated again in the second loop rather than stored, so
that the vector loop writes nothing but results.

Every function is `njit(forceinline=True)`: compiled once, on its own, with
error_model="numpy" and no fastmath, and then inlined by LLVM (its
`alwaysinline` attribute) into each caller before the loop vectoriser runs.
Inlining at numba's IR level (`inline="always"`) vectorises the same loops
but types every helper again at every call site (five times the compile
time), and compiles them with the caller's flags. Here the caller's flags
stay the caller's: its fastmath cannot reach vecmath's error-free
transformations (two-sum, the split products), which reassociation or
contraction would break, and its error_model cannot put division checks
into them. No function needs FMA. The polynomials and the reductions whose
products are exact allow contraction (`_jit_contract`): on a CPU with FMA
that takes a quarter off the eggcrate packet and changes results in the last
bit, within the same bounds (tests/test_vecmath.py checks a target without
FMA, bench/vecmath_costs.py this machine's).
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_jit = njit(forceinline=True, error_model="numpy")
# For the functions whose every a*b + c may be fused to an FMA without harm: polynomials, and sums
# whose products are exact. The error-free transformations (two-sum, two-prod, the truncated heads
# of pow's logarithm) stay strict: a fused product there would break them.
_jit_contract = njit(forceinline=True, error_model="numpy", fastmath={"contract"})

INF = math.inf

# --- bits and error-free transformations ----------------------------------------------------------


@intrinsic
def _bits(typingctx, x):
    """The IEEE bits of a float64 as an int64 (a bitcast: free, and vectorised as one)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, i):
    """The float64 whose IEEE bits are the int64 i."""
    if i != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@intrinsic
def _llvm_sqrt(typingctx, x):
    """LLVM's sqrt intrinsic: the instruction alone. numba's math.sqrt calls libm's sqrt, which LLVM turns
    into the instruction and, on a generic x86-64 target, a branch to libm for negative arguments (errno)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.call(builder.module.declare_intrinsic("llvm.sqrt", [ir.DoubleType()]), args)

    return types.float64(types.float64), codegen


# Adding 1.5·2^52 rounds |v| < 2^51 to the nearest integer, which the low mantissa bits then hold.
MAGIC = 6755399441055744.0
MAGIC_BITS = 0x4338000000000000
SPLIT_MASK = -(1 << 27)  # clears the 27 low mantissa bits: what is left has 26 significant bits
EXPONENT_ONE = 0x3FF0000000000000
MANTISSA = 0x000FFFFFFFFFFFFF
SMALLEST_NORMAL = 2.2250738585072014e-308
TWO_54 = 18014398509481984.0


@_jit_contract
def _round(v):
    """(k, k as int64) for the integer k nearest v, |v| < 2^51: no float → int conversion, which AVX2 lacks."""
    t = v + MAGIC
    return t - MAGIC, _bits(t) - MAGIC_BITS


@_jit
def _two_sum(a, b):
    """s + e == a + b exactly, s = fl(a + b) (Knuth; any order of magnitudes)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@_jit
def _fast_two_sum(a, b):
    """s + e == a + b exactly when |a| >= |b| or a == 0 (Dekker)."""
    s = a + b
    return s, b - (s - a)


@_jit
def _split(a):
    """a == hi + lo with hi of 26 significant bits (cut by a mask, so that contraction cannot change it)."""
    hi = _from_bits(_bits(a) & SPLIT_MASK)
    return hi, a - hi


@_jit
def _two_prod(a, b):
    """p + e == a*b to 2^-105 relative, p = fl(a*b), without FMA (Dekker's product on masked halves)."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, (((ah * bh - p) + ah * bl) + al * bh) + al * bl


@_jit
def _scale(y, kf, k):
    """y · 2^k, rounded once, for y near 1 and an integer |k| <= 2000 (kf == k as a float).

    k is split in two halves, each a valid exponent, so that results which
    overflow give inf and those which underflow are rounded once to a
    subnormal or zero, as libm's are.
    """
    _, k1 = _round(0.5 * kf)
    return (y * _from_bits((k1 + 1023) << 52)) * _from_bits((k - k1 + 1023) << 52)


@_jit_contract
def _horner(c, x):
    """c[0] + c[1] x + c[2] x^2 + ... for a tuple of constants (numba unrolls the loop and folds the constants)."""
    out = c[len(c) - 1]
    for i in range(len(c) - 2, -1, -1):
        out = out * x + c[i]
    return out


@_jit
def _flip_sign(v, bit):
    """v with its sign flipped when bit (an int64) is 2, unchanged when it is 0."""
    return _from_bits(_bits(v) ^ (bit << 62))


# --- sin, cos ---------------------------------------------------------------------------------------

TRIG_LIMIT = 1048576.0  # 2^20: k = round(x·2/π) < 2^20, so k times a 33-bit piece of π/2 is exact
TWO_OVER_PI = 0.6366197723675814
# π/2 = PIO2_1 + PIO2_2 + PIO2_3 + PIO2_4 to 2^-152: three 33-bit pieces and the rest.
PIO2_1 = 1.5707963267341256
PIO2_2 = 6.077100506303966e-11
PIO2_3 = 2.0222662487111665e-21
PIO2_4 = 8.4784276603689e-32
# sin r = r + r^3 S(r^2) and cos r = 1 - r^2/2 + r^4 C(r^2) on |r| <= π/4 (bench/vecmath_fit.py):
# relative errors 2^-57.9 and 2^-63.9.
SIN_POLY = (
    -0.1666666666666663,
    0.00833333333332184,
    -0.00019841269829358528,
    2.7557313538514467e-06,
    -2.505073438936723e-08,
    1.589543330200802e-10,
)
COS_POLY = (
    0.041666666666666595,
    -0.0013888888888873342,
    2.480158728900208e-05,
    -2.755731421703884e-07,
    2.087570539602098e-09,
    -1.1358749239142962e-11,
)


@_jit
def trig_in_range(x):
    """True where sin, cos and sincos are accurate: |x| <= 2^20 (False for NaN and ±inf)."""
    return abs(x) <= TRIG_LIMIT


sin_in_range = cos_in_range = sincos_in_range = trig_in_range


@_jit_contract
def _reduce_half_pi(x):
    """(r, rl, q): x = k·π/2 + r + rl with q = k mod 4 (as int64), |r| <= π/4 (a hair more), for |x| <= 2^20.

    k·PIO2_1, k·PIO2_2 and k·PIO2_3 are exact (k < 2^20, 33-bit pieces),
    x - k·PIO2_1 is exact (Sterbenz) and the two-sums are (the second may be
    Dekker's: where |b| < |k·PIO2_3|, b is a multiple of 2^-66 within
    2^-47.7 of k·PIO2_3, a multiple of 2^-97, so b - k·PIO2_3 is exact), so r + rl is off
    only by the rounding of the small tail (eb + ec - k·PIO2_4) and by π/2's
    own 2^-152: about 2^-106 |r| + 2^-130. Even the double nearest a multiple
    of π/2 in range (45.553093477052, |r| = 2^-60.5) keeps 70 good bits.
    """
    k, q = _round(x * TWO_OVER_PI)
    a = x - k * PIO2_1
    b, eb = _two_sum(a, -(k * PIO2_2))
    c, ec = _fast_two_sum(b, -(k * PIO2_3))  # exact: either |b| >= |k·PIO2_3|, or b - k·PIO2_3 is exact
    lo = (eb + ec) - k * PIO2_4
    r, rl = _fast_two_sum(c, lo)
    return r, rl, q


@_jit_contract
def _sin_kernel(r, rl):
    """sin(r + rl) for |r| <= π/4, |rl| <= ulp(r): sin r + rl·cos r, to first order in rl."""
    z = r * r
    s = _horner(SIN_POLY, z)
    return r + ((z * r) * s + rl * (1.0 - 0.5 * z))


@_jit_contract
def _cos_kernel(r, rl):
    """cos(r + rl) for |r| <= π/4: 1 - r^2/2 is summed with its rounding error put back."""
    z = r * r
    c = _horner(COS_POLY, z)
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * z * c - r * rl))


@_jit
def sincos(x):
    """(sin x, cos x) with one shared reduction; within 1 ulp for |x| <= 2^20 (see trig_in_range)."""
    r, rl, q = _reduce_half_pi(x)
    s = _sin_kernel(r, rl)
    c = _cos_kernel(r, rl)
    odd = (q & 1) != 0
    sin_x = _flip_sign(c if odd else s, q & 2)
    cos_x = _flip_sign(s if odd else c, (q + 1) & 2)
    return (x if x == 0.0 else sin_x), cos_x  # sin(-0) = -0: the reduction's sums give +0


@_jit
def sin(x):
    """sin x within 1 ulp for |x| <= 2^20 (see trig_in_range); the unused cosine is dropped by LLVM."""
    return sincos(x)[0]


@_jit
def cos(x):
    """cos x within 1 ulp for |x| <= 2^20 (see trig_in_range)."""
    return sincos(x)[1]


# --- exp, log, pow ----------------------------------------------------------------------------------

INV_LN2 = 1.4426950408889634
LN2_HI = 0.6931471805598903  # 42 significant bits: k·LN2_HI is exact for |k| < 2^11
LN2_LO = 5.497923018708371e-14  # ln 2 - LN2_HI
EXP_CLAMP = 800.0  # exp(±800) already overflows / underflows to 0: clamping keeps |k| < 2^11
SQRT2 = 1.4142135623730951
# exp r = 1 + r + r^2 E(r) on |r| <= ln2/2 (bench/vecmath_fit.py): relative error 2^-57.
EXP_POLY = (
    0.5,
    0.16666666666666688,
    0.041666666666666824,
    0.008333333333313894,
    0.0013888888888777893,
    0.00019841269903351624,
    2.4801587556966905e-05,
    2.7557228836647216e-06,
    2.755708841793354e-07,
    2.5114361333486177e-08,
    2.0977497528328314e-09,
)
# log(1 + f) = 2s + s z L(z), s = f/(2 + f), z = s^2, |s| <= 3 - 2√2: relative error 2^-59.5.
LOG_POLY = (
    0.6666666666666734,
    0.3999999999941705,
    0.2857142874189058,
    0.2222219862189226,
    0.18183561889698405,
    0.15314110849797596,
    0.14795364037581019,
)


@_jit_contract
def _exp_reduced(hi, lo):
    """(u, kf, k): exp(hi + lo) = (1 + u)·2^k, |u| <= 0.42, for |hi| <= EXP_CLAMP and |lo| <= 2^-40 |hi|.

    r = hi - k ln2 is exact in two pieces (r_hi exact by Sterbenz, r_lo small);
    the polynomial sees r rounded once, but the sum keeps r_hi and r_lo apart
    so that their rounding does not reach the result.
    """
    kf, k = _round(hi * INV_LN2)
    r_hi = hi - kf * LN2_HI
    r_lo = kf * LN2_LO - lo
    r = r_hi - r_lo
    e = _horner(EXP_POLY, r)
    return r_hi + ((r * r) * e - r_lo), kf, k


@_jit
def _clamp_exp_argument(x):
    """x limited to ±EXP_CLAMP; NaN stays NaN (both comparisons are False for it)."""
    x = EXP_CLAMP if x > EXP_CLAMP else x
    return -EXP_CLAMP if x < -EXP_CLAMP else x


@_jit
def exp_in_range(x):
    """Always True: exp is accurate for every double, NaN and ±inf included (a constant LLVM folds away)."""
    return True


@_jit
def exp(x):
    """e^x within 1 ulp for every double: overflow gives inf, underflow a once-rounded subnormal or 0."""
    u, kf, k = _exp_reduced(_clamp_exp_argument(x), 0.0)
    return _scale(1.0 + u, kf, k)


@_jit
def _normalize(x, split):
    """(m, kf): x = m·2^kf with m in [split/2, split), for positive finite x (subnormals scaled by 2^54 first)."""
    tiny = x < SMALLEST_NORMAL
    ix = _bits(x * TWO_54 if tiny else x)
    m = _from_bits((ix & MANTISSA) | EXPONENT_ONE)
    biased = _from_bits((ix >> 52) + MAGIC_BITS) - MAGIC  # the exponent field as a float, without int → float
    big = m >= split
    kf = biased - (1077.0 if tiny else 1023.0) + (1.0 if big else 0.0)
    return (0.5 * m if big else m), kf


@_jit
def log_in_range(x):
    """True where log is accurate: 0 < x < inf, subnormals included (False for NaN)."""
    return (x > 0.0) & (x < INF)


@_jit
def log(x):
    """ln x within 1 ulp for 0 < x < inf (see log_in_range).

    x = 2^k (1 + f) with 1 + f in [√2/2, √2); ln(1 + f) = 2 atanh(s),
    s = f/(2 + f), written as f - f²/2 + s(f²/2 + R) so that the large terms
    are exact and only R, a small correction, comes from the polynomial.
    """
    m, kf = _normalize(x, SQRT2)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    r = z * _horner(LOG_POLY, z)
    hfsq = 0.5 * f * f
    return kf * LN2_HI - ((hfsq - (s * (hfsq + r) + kf * LN2_LO)) - f)


SQRT3 = 1.7320508075688772
SQRT1_5 = 1.224744871391589
LOG15_HI = 0.40546510810827385  # ln 1.5 to 41 bits: a multiple of 2^-42, as k·LN2_HI is, so their sum is exact
LOG15_LO = -1.094708713660664e-13
TWO_THIRDS_HI = 0.6666666567325592  # 26 bits: its product with a 26-bit number is exact
TWO_THIRDS_LO = 9.934107462565104e-09
POW_Y_LIMIT = 1e300  # |y| below this keeps y·ln x finite; beyond, x^y is 0, 1 or inf and libm says which
# ln(m/bp) = (2/3) s (3 + z + z^2 P(z)), s = (m - bp)/(m + bp), z = s^2, |s| <= 0.102: relative error 2^-71.
POW_POLY = (
    0.5999999999999946,
    0.42857142857851943,
    0.3333333298294009,
    0.2727281219515011,
    0.23066089459754252,
    0.2069704402017136,
)


@_jit
def _trunc(a):
    """a cut to 26 significant bits (by a mask): products of two such numbers are exact."""
    return _from_bits(_bits(a) & SPLIT_MASK)


@_jit
def _log_dd(x):
    """(h, l): ln x = h + l to about 2^-68 relative, for 0 < x < inf: the logarithm pow needs.

    As fdlibm's pow does: m in [√3/2, √3) is compared with bp = 1 or 1.5, so
    |s| = |m - bp|/(m + bp) <= 0.102; s, 3 + s² + ... and their product are
    carried as a 26-bit head (products of heads are exact) and a small tail.
    """
    m, kf = _normalize(x, SQRT3)
    upper = m >= SQRT1_5
    bp = 1.5 if upper else 1.0
    u = m - bp  # exact (Sterbenz)
    v = m + bp
    vh = _trunc(v)
    vl = m - (vh - bp)  # v = vh + vl exactly
    ss = u / v
    sh = _trunc(ss)
    sl = ((u - sh * vh) - sh * vl) / v  # s = sh + sl
    zh = sh * sh  # exact
    z = ss * ss
    r = (z * z) * _horner(POW_POLY, z) + sl * (sh + ss)
    th = _trunc(3.0 + zh + r)
    tl = r - ((th - 3.0) - zh)  # 3 + s² + s⁴P = th + tl
    ph = sh * th  # exact
    pl = sl * th + tl * ss
    p_hi = _trunc(ph + pl)
    p_lo = pl - (p_hi - ph)  # s·(3 + s² + ...) = p_hi + p_lo
    hi = kf * LN2_HI + (LOG15_HI if upper else 0.0)  # exact
    mid = TWO_THIRDS_HI * p_hi  # exact
    lo = ((kf * LN2_LO + (LOG15_LO if upper else 0.0)) + TWO_THIRDS_LO * p_hi) + (2.0 / 3.0) * p_lo
    s, e = _two_sum(hi, mid)
    return _fast_two_sum(s, e + lo)


@_jit
def pow_in_range(x, y):
    """True where pow is accurate: 0 < x < inf and |y| < 1e300 (False when either is NaN).

    Everything else goes to math.pow (numba's `x ** y`, C99 pow): x <= 0
    (NaN for a non-integer y, ±|x|^y for an integer one, the signed zeros and
    infinities of C99 Annex F), x = inf, and the y so large that x^y can only
    be 0, 1 or inf.
    """
    return (x > 0.0) & (x < INF) & (abs(y) < POW_Y_LIMIT)


@_jit
def pow(x, y):
    """x^y within 1 ulp where pow_in_range(x, y): exp(y ln x) with y ln x in double-double.

    An error e in y·ln x is a relative error e in the result, and |y ln x|
    reaches 745 before x^y underflows: ln x is kept to 2^-68 so that this
    stays below a quarter ulp.
    """
    lh, ll = _log_dd(x)
    ph, pe = _two_prod(y, lh)
    pl = pe + y * ll if abs(ph) <= EXP_CLAMP else 0.0  # clamped: the tail no longer matches the head
    u, kf, k = _exp_reduced(_clamp_exp_argument(ph), pl)
    return _scale(1.0 + u, kf, k)


# --- atan, atan2 ------------------------------------------------------------------------------------

# atan t = t + t^3 A(t^2) on |t| <= 7/16 (bench/vecmath_fit.py): relative error 2^-57.7.
ATAN_POLY = (
    -0.3333333333333292,
    0.19999999999873752,
    -0.14285714272267253,
    0.11111110395280674,
    -0.09090886880453487,
    0.07691872310311546,
    -0.06661034768147932,
    0.05833327867887212,
    -0.04975929622039837,
    0.03651061592617084,
    -0.01626583842614925,
)
# atan(1/2), atan(1), atan(3/2), atan(inf) in two parts
ATAN_HALF_HI, ATAN_HALF_LO = 0.4636476090008061, 2.2698777452961687e-17
PIO4_HI, PIO4_LO = 0.7853981633974483, 3.061616997868383e-17
ATAN_THREE_HALVES_HI, ATAN_THREE_HALVES_LO = 0.982793723247329, 1.3903311031230998e-17
PIO2_HI, PIO2_LO = 1.5707963267948966, 6.123233995736766e-17
PI_HI, PI_LO = 3.141592653589793, 1.2246467991473532e-16


@_jit_contract
def _atan_dd(a, extra):
    """(h, l) = atan(a) + extra for a >= 0 (or NaN, which gives NaN), |extra| <= 2^-50 a.

    atan a = atan c + atan((a - c)/(1 + a c)) for the c in {0, 1/2, 1, 3/2, inf}
    nearest a (fdlibm's intervals), so that |t| <= 7/16; the numerators are
    exact, and the five cases are chosen by selects, all computed.
    """
    i1 = a >= 0.4375
    i2 = a >= 0.6875
    i3 = a >= 1.1875
    i4 = (a >= 2.4375) | (a != a)  # NaN goes with inf: -1/NaN is NaN
    num = a
    den = 1.0
    hi = 0.0
    lo = 0.0
    num = 2.0 * a - 1.0 if i1 else num
    den = 2.0 + a if i1 else den
    hi = ATAN_HALF_HI if i1 else hi
    lo = ATAN_HALF_LO if i1 else lo
    num = a - 1.0 if i2 else num
    den = a + 1.0 if i2 else den
    hi = PIO4_HI if i2 else hi
    lo = PIO4_LO if i2 else lo
    num = a - 1.5 if i3 else num
    den = 1.0 + 1.5 * a if i3 else den
    hi = ATAN_THREE_HALVES_HI if i3 else hi
    lo = ATAN_THREE_HALVES_LO if i3 else lo
    num = -1.0 if i4 else num
    den = a if i4 else den
    hi = PIO2_HI if i4 else hi
    lo = PIO2_LO if i4 else lo
    t = num / den
    z = t * t
    u = t + ((z * t) * _horner(ATAN_POLY, z) + (lo + extra))
    return _fast_two_sum(hi, u)


@_jit
def atan_in_range(x):
    """Always True: atan is accurate for every double, NaN and ±inf included."""
    return True


@_jit
def atan(x):
    """atan x within 1 ulp for every double (atan(±inf) = ±π/2, atan(-0) = -0)."""
    h, l = _atan_dd(abs(x), 0.0)
    return math.copysign(h + l, x)


@_jit
def atan2_in_range(y, x):
    """Always True: atan2 is accurate for every pair, with C99's signed zeros, infinities and NaN."""
    return True


@_jit
def atan2(y, x):
    """atan2(y, x) within 1 ulp for every pair of doubles, C99's special cases included.

    q = min(|x|, |y|) / max(|x|, |y|) is carried with its rounding error
    (q + ql), atan q is put in the octant by adding or subtracting it from 0,
    π/2 or π in double-double, and y gives the sign. 0/0 counts as q = 0 and
    inf/inf as q = 1, which is what C99 asks of atan2(±0, ±0) and atan2(±inf, ±inf).
    """
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    n = ax if swap else ay
    d = ay if swap else ax
    q = n / d
    pq, pe = _two_prod(q, d)
    ql = ((n - pq) - pe) / d
    ql = ql if (d > 0.0) & (d < INF) else 0.0
    q = 0.0 if (d == 0.0) & (n == 0.0) else q  # both tests, so that NaN stays NaN
    q = 1.0 if (n == INF) & (d == INF) else q
    h, l = _atan_dd(q, ql / (1.0 + q * q))
    x_negative = math.copysign(1.0, x) < 0.0  # the sign bit: x = -0 counts as negative
    offset_hi = PIO2_HI if swap else (PI_HI if x_negative else 0.0)
    offset_lo = PIO2_LO if swap else (PI_LO if x_negative else 0.0)
    negate = swap != x_negative
    h = -h if negate else h
    l = -l if negate else l
    s, e = _two_sum(offset_hi, h)
    return math.copysign(s + (e + (offset_lo + l)), y)


# --- tanh -------------------------------------------------------------------------------------------

TANH_SMALL = 0.4  # below, the odd polynomial; above, 1 - 2/(e^2|x| + 1) in double-double
TANH_CLAMP = 20.0  # tanh 20 rounds to 1 (1 - tanh 20 < 2^-54), and e^40 is far from overflow
# tanh x = x + x^3 T(x^2) on |x| <= TANH_SMALL (bench/vecmath_fit.py): relative error 2^-59.1.
TANH_POLY = (
    -0.3333333333333321,
    0.13333333333302094,
    -0.05396825394114683,
    0.021869487381679934,
    -0.008863207658820212,
    0.003591720253196024,
    -0.0014521361070514729,
    0.0005695643086755454,
    -0.00017460014989928611,
)


@_jit
def tanh_in_range(x):
    """Always True: tanh is accurate for every double, NaN and ±inf included."""
    return True


@_jit
def tanh(x):
    """tanh x within 1 ulp for every double (tanh(±inf) = ±1, tanh(-0) = -0).

    Both forms are computed and one is selected. Above TANH_SMALL, e = e^2|x|
    comes from exp's reduction as a double-double and 1 - 2/(e + 1) is formed
    with its rounding errors carried, so that only exp's own error (2^-55 of e)
    reaches the result.
    """
    a = abs(x)
    z = a * a
    small = a + (z * a) * _horner(TANH_POLY, z)
    u, kf, k = _exp_reduced(2.0 * (TANH_CLAMP if a > TANH_CLAMP else a), 0.0)
    scale = _from_bits((k + 1023) << 52)
    yh, yl = _fast_two_sum(1.0, u)
    dh, de = _two_sum(yh * scale, 1.0)
    dl = de + yl * scale  # e + 1 = dh + dl
    qh = 2.0 / dh
    ph, pe = _two_prod(qh, dh)
    ql = (((2.0 - ph) - pe) - qh * dl) / dh  # 2/(e + 1) = qh + ql
    sh, se = _two_sum(1.0, -qh)
    large = sh + (se - ql)
    return math.copysign(small if a < TANH_SMALL else large, x)


# --- sqrt -------------------------------------------------------------------------------------------


@_jit
def sqrt_in_range(x):
    """Always True: sqrt is IEEE's correctly rounded square root for every double (NaN below -0, sqrt(-0) = -0)."""
    return True


@_jit
def sqrt(x):
    """The correctly rounded square root, as math.sqrt, but never a libm call (vsqrtpd in a vector loop)."""
    return _llvm_sqrt(x)
