"""`cpf gains ... --estimator E --delay S` prints the delay certificate beside the others
(analysis/delay_certificate.py through ground_station/gains.py); bad values are one line and
exit code 2, before anything is solved."""

import json

import pytest
from typer.testing import CliRunner

from analysis.delay_certificate import delay_certificate
from cli import app

runner = CliRunner()
PAPER = ["gains", "--edges", "1-2,2-3", "--a1", "1", "--a2", "1.6"]


def test_json_carries_the_certificates_numbers_and_the_lemma4_ones():
    res = runner.invoke(app, [*PAPER, "--estimator", "reported_rate", "--delay", "0.5", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    dc = data["delay_certificate"]
    want = delay_certificate(((1, 2), (2, 3)), 1.0, 1.6, "reported_rate", 0.5, 10.0, 0.5)
    assert dc["decay_rate_per_s"] == pytest.approx(want.decay_rate_per_s, rel=1e-12)
    assert dc["decay_rate_per_s"] == pytest.approx(0.2125, abs=1e-3)
    assert dc["delay_margin_s"] == pytest.approx(0.6) and dc["converges"] is True
    assert data["eq14"]["lambda_c"] == pytest.approx(0.9844, abs=1e-4)    # the others stay


def test_no_margin_is_null_in_json_and_said_in_text():
    res = runner.invoke(app, [*PAPER, "--estimator", "reference_rate", "--delay", "1",
                              "--control-hz", "5", "--json"])
    assert res.exit_code == 0, res.output
    dc = json.loads(res.stdout)["delay_certificate"]
    assert dc["delay_margin_s"] is None and dc["control_hz"] == 5.0 and dc["delay_ticks"] == 5
    res = runner.invoke(app, [*PAPER, "--estimator", "reference_rate", "--delay", "1",
                              "--control-hz", "5"])
    assert "delay margin: none up to 10 s" in res.stdout
    assert "coordination error decays at" in res.stdout


def test_a_diverging_delay_says_so():
    res = runner.invoke(app, [*PAPER, "--estimator", "reported_rate", "--delay", "1"])
    assert res.exit_code == 0, res.output
    assert "DIVERGES: grows at 0.465/s" in res.stdout
    assert "delay margin = 0.6 s (6 ticks" in res.stdout


def test_without_delay_options_nothing_changes():
    res = runner.invoke(app, [*PAPER, "--json"])
    assert "delay_certificate" not in json.loads(res.stdout)


@pytest.mark.parametrize("args, needle", [
    (["--estimator", "telepathy"], "estimator 'telepathy'"),
    (["--delay", "-1"], "delay = -1.0"),
    (["--delay", "nan"], "delay = nan"),
    (["--delay", "1", "--control-hz", "0"], "control_hz = 0.0"),
    (["--delay", "1", "--v-l", "inf"], "v_L = inf"),
    (["--delay", "1", "--a1", "0"], "a1"),
])
def test_bad_values_are_one_line_and_exit_2(args, needle):
    base = list(PAPER)
    if "--a1" in args:
        base[base.index("--a1") + 1] = args[args.index("--a1") + 1]
        args = [a for i, a in enumerate(args) if a != "--a1" and (i == 0 or args[i - 1] != "--a1")]
    res = runner.invoke(app, [*base, *args])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert needle in err and len(err.splitlines()) == 1
