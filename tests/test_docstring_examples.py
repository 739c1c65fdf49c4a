"""The ``>>>`` examples in the package's docstrings run and print what they show (the API reference
renders them; a changed behaviour fails here, not in a reader's session)."""

from __future__ import annotations

import doctest
import importlib

from tests.test_docs import public_modules


def test_every_docstring_example_runs_as_shown():
    finder, runner = doctest.DocTestFinder(), doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    examples = 0
    for name in public_modules():
        module = importlib.import_module(name)
        for test in finder.find(module, name):
            examples += len(test.examples)
            runner.run(test)
    assert examples >= 4  # soft_argmax, disp_to_depth, … (not an empty walk)
    assert runner.failures == 0, f"{runner.failures} docstring example(s) failed (their output is above)"
