"""Public surface and start-up cost."""

import subprocess
import sys

import assistme_study as am


def test_every_public_name_resolves():
    for name in am.__all__:
        assert getattr(am, name) is not None, name
    assert sorted(dir(am)) == sorted(am.__all__)


def test_import_and_help_do_not_load_heavy_libraries():
    code = ("import sys, assistme_study, assistme_study.cli; "
            "heavy = [m for m in ('pandas', 'scipy', 'matplotlib', 'pingouin', 'statsmodels', "
            "'seaborn', 'numpy') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


def test_unknown_attribute_is_an_attribute_error():
    import pytest

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        am.nope  # noqa: B018
