"""A small builder that writes scalar arithmetic as shader Math nodes.

Node trees are data; writing the camera model as ~150 Math nodes by hand would be unreadable.
`NodeMath` takes sockets or numbers and returns sockets, so the formulas read like formulas.
"""

from __future__ import annotations


class NodeMath:
    def __init__(self, tree, x0: float = 0.0):
        self.tree = tree
        self.nodes = tree.nodes
        self.links = tree.links
        self._x = x0
        self._count = 0

    def _feed(self, node, index, value):
        if isinstance(value, (int, float)):
            node.inputs[index].default_value = float(value)
        else:
            self.links.new(value, node.inputs[index])

    def op(self, operation, a, b=None, c=None, label=None):
        node = self.nodes.new("ShaderNodeMath")
        node.operation = operation
        node.use_clamp = False
        node.location = (self._x + 180 * (self._count // 40), -60 * (self._count % 40))
        self._count += 1
        if label:
            node.label = label
        for i, v in enumerate((a, b, c)):
            if v is not None:
                self._feed(node, i, v)
        return node.outputs[0]

    # arithmetic
    def add(self, a, b):
        return self.op("ADD", a, b)

    def sub(self, a, b):
        return self.op("SUBTRACT", a, b)

    def mul(self, a, b):
        return self.op("MULTIPLY", a, b)

    def div(self, a, b):
        return self.op("DIVIDE", a, b)

    def madd(self, a, b, c):
        """a * b + c"""
        return self.op("MULTIPLY_ADD", a, b, c)

    def sqrt(self, a):
        return self.op("SQRT", a)

    def atan(self, a):
        return self.op("ARCTANGENT", a)

    def atan2(self, y, x):
        return self.op("ARCTAN2", y, x)

    def tan(self, a):
        return self.op("TANGENT", a)

    def maximum(self, a, b):
        return self.op("MAXIMUM", a, b)

    # comparisons give 1.0 or 0.0
    def greater(self, a, b):
        return self.op("GREATER_THAN", a, b)

    def less(self, a, b):
        return self.op("LESS_THAN", a, b)

    def equals(self, a, b):
        return self.op("COMPARE", a, b, 0.25)

    def select(self, flag, when_true, when_false):
        """flag in {0, 1}: flag * when_true + (1 - flag) * when_false.

        Written with plain MULTIPLY and ADD so that Cycles' constant folding (x * 0 = 0,
        x + 0 = x) removes the unused branch when the flag is a constant group input."""
        return self.add(self.mul(flag, when_true), self.mul(self.sub(1.0, flag), when_false))

    def poly(self, x, coefficients):
        """1 + c1 x + c2 x^2 + ... (Horner), for sockets or numbers as coefficients.

        MULTIPLY then ADD rather than MULTIPLY_ADD: zero coefficients then fold away."""
        acc = coefficients[-1]
        for c in reversed(coefficients[:-1]):
            acc = self.add(self.mul(acc, x), c)
        return self.add(self.mul(acc, x), 1.0)
