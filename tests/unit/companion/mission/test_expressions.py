import math
import time

import numpy as np
import pytest

from companion.mission.expressions import ExpressionError, compile_expression


def test_paper_expression_evaluates_elementwise():
    e = compile_expression("pi/3 - k*pi/60 + (k*pi/120)**2")
    k = np.arange(5.0)
    assert np.allclose(e(k, 0.0), math.pi / 3 - k * math.pi / 60 + (k * math.pi / 120) ** 2)
    assert e.uses_k and not e.uses_t and not e.is_constant
    assert compile_expression("max(t, 2*sin(t), abs(-1))")(0.0, 0.5) == 1.0
    assert compile_expression("pi/1.6").constant_value() == pytest.approx(math.pi / 1.6)


@pytest.mark.parametrize("text, why", [
    ("__import__('os').system('true')", "not allowed"),
    ("k.real", "Attribute"),
    ("open", "unknown name"),
    ("k if t else 1", "IfExp"),
    ("k > 1", "Compare"),
    ("[1, 2]", "List"),
    ("'a' * 3", "only numbers"),
    ("lambda: 1", "Lambda"),
    ("sin(1, 2)", "takes 1 argument"),
    ("k // 2", "FloorDiv"),
    ("sin(x=1)", "keyword"),
    ("", "empty"),
    ("1 +", "does not parse"),
    ("k" + "+k" * 400, "longer than"),
])
def test_anything_else_is_rejected(text, why):
    with pytest.raises(ExpressionError, match=why):
        compile_expression(text)


def test_power_towers_overflow_to_inf_instead_of_hanging():
    t0 = time.perf_counter()
    assert compile_expression("9**9**9")() == math.inf
    assert time.perf_counter() - t0 < 10.0  # a hang catcher (expanding would take hours)
