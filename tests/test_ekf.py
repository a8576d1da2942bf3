"""The EKF baseline: the filter on known inputs (as robot_localization's own tests drive it),
its config file, and whole runs on converted synthetic sequences."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.baselines.ekf import (
    EKF,
    STATE,
    EKFConfig,
    Measurement,
    run_ekf,
    sequence_measurements,
    wrap_angle,
)
from marslgpr_data.baselines.ekf.filter import wrap_angles
from marslgpr_data.baselines.predictions import WindowPredictions, with_stamps, write_predictions
from marslgpr_data.catalogue import load_manifest
from marslgpr_data.errors import ConfigError, DataError, ParameterError
from marslgpr_data.h5 import open_sequence
from marslgpr_data.synth import DriveProfile, SynthConfig, synthesize
from marslgpr_data.topics import default_topics_path

from .helpers import load_truth

X, Y, YAW, VX, VY, YAW_RATE = range(6)
PACKAGED = Path(__file__).parents[1] / "marslgpr_data" / "baselines" / "ekf" / "default.toml"


def _filter(covariance: float = 1.0, **config: object) -> EKF:
    return EKF(EKFConfig(**config), covariance=np.eye(8) * covariance, stamp=0.0)  # type: ignore[arg-type]


# --- the filter on its own ---------------------------------------------------------------------


def test_a_precise_measurement_pulls_the_state_to_it_and_a_second_one_converges() -> None:
    ekf = _filter()
    assert ekf.update(Measurement(0.0, ("x", "y"), [2.0, -3.0], np.diag([1e-8, 1e-8])))
    np.testing.assert_allclose(ekf.state[[X, Y]], [2.0, -3.0], atol=1e-7)
    np.testing.assert_allclose(np.diag(ekf.covariance)[[X, Y]], 1e-8, rtol=1e-6)
    np.testing.assert_allclose(ekf.state[2:], 0.0)  # nothing else observed or correlated
    # Two equally good measurements of one state: the mean, with half the variance.
    ekf = _filter(covariance=1e6)
    ekf.update(Measurement(0.0, (VX,), [1.0], [[0.04]]))
    ekf.update(Measurement(0.0, (VX,), [2.0], [[0.04]]))
    assert ekf.state[VX] == pytest.approx(1.5, abs=1e-6)
    assert ekf.covariance[VX, VX] == pytest.approx(0.02, rel=1e-6)
    # Many noisy ones: the state converges on their mean, the variance falls as 1/n.
    rng = np.random.default_rng(0)
    values = 0.7 + rng.normal(0.0, 0.1, 400)
    for value in values:
        ekf.update(Measurement(0.0, ("yaw_rate",), [value], [[0.01]]))
    assert ekf.state[YAW_RATE] == pytest.approx(values.mean(), abs=1e-6)
    assert ekf.covariance[YAW_RATE, YAW_RATE] == pytest.approx(0.01 / 400, rel=1e-3)


def test_the_process_model_moves_the_state_and_grows_its_covariance() -> None:
    ekf = EKF(EKFConfig(), state=[1.0, 2.0, math.pi / 2, 0.5, 0.1, 0.2, 0.3, -0.1], stamp=10.0)
    ekf.predict(12.0)
    dt, c, s = 2.0, 0.0, 1.0
    bx, by = 0.5 * dt + 0.5 * 0.3 * dt**2, 0.1 * dt + 0.5 * -0.1 * dt**2
    expected = [1.0 + c * bx - s * by, 2.0 + s * bx + c * by, math.pi / 2 + 0.4, 0.5 + 0.6, 0.1 - 0.2, 0.2, 0.3, -0.1]
    np.testing.assert_allclose(ekf.state, expected, atol=1e-12)
    # Q is per second: 2 s of prediction from 1e-9 add 2 Q on the diagonal (plus what F carries).
    assert ekf.covariance[YAW_RATE, YAW_RATE] == pytest.approx(1e-9 + 2 * 0.02)
    assert ekf.covariance[X, X] > 2 * 0.05
    assert ekf.stamp == 12.0
    with pytest.raises(ParameterError, match="before the filter's time"):
        ekf.predict(11.0)


def test_the_jacobian_is_the_process_models_derivative() -> None:
    """Column j of F, read through the covariance: from P = e_j e_j^T and no process noise, a
    prediction gives F e_j e_j^T F^T, whose column j is F's (F[j, j] = 1). Against central
    differences of the state's own prediction."""
    rng = np.random.default_rng(3)
    quiet = EKFConfig(process_noise=(0.0,) * 8)
    for _ in range(10):
        state, dt = rng.normal(0.0, 1.0, 8), float(rng.uniform(0.05, 1.0))
        for j in range(8):
            unit = np.zeros((8, 8))
            unit[j, j] = 1.0
            ekf = EKF(quiet, state=state, covariance=unit, stamp=0.0)
            ekf.predict(dt)
            step = np.zeros(8)
            step[j] = 1e-6
            ahead, behind = EKF(quiet, state=state + step, stamp=0.0), EKF(quiet, state=state - step, stamp=0.0)
            ahead.predict(dt)
            behind.predict(dt)
            difference = ahead.state - behind.state
            difference[YAW] = wrap_angle(difference[YAW])
            np.testing.assert_allclose(ekf.covariance[:, j], difference / 2e-6, atol=1e-6)


def _drive(v: float, omega: float, seconds: float, yaw0: float = 0.0, rate_hz: float = 50.0) -> EKF:
    """Wheel odometry (vx = v, vy = 0, yaw rate) and IMU yaw of a drive at constant v and omega,
    each at ``rate_hz``, the IMU half a period after the wheels."""
    config = EKFConfig()
    ekf = EKF(config, state=[0.0, 0.0, yaw0, v, 0.0, omega, 0.0, 0.0], stamp=0.0)
    odometry = np.diag(
        [config.wheels_velocity_variance, config.wheels_lateral_variance, config.wheels_yaw_rate_variance]
    )
    period = 1.0 / rate_hz
    for k in range(1, round(seconds * rate_hz) + 1):
        t = k * period
        assert ekf.update(Measurement(t - period / 2, ("vx", "vy", "yaw_rate"), [v, 0.0, omega], odometry, "wheels"))
        imu = np.diag([config.imu_yaw_variance, config.imu_yaw_rate_variance])
        assert ekf.update(Measurement(t, ("yaw", "yaw_rate"), [wrap_angle(yaw0 + omega * t), omega], imu, "imu"))
    return ekf


def test_a_straight_drive_ends_where_it_should() -> None:
    ekf = _drive(0.4, 0.0, 30.0, yaw0=0.3)
    np.testing.assert_allclose(ekf.state[[X, Y]], 0.4 * 30.0 * np.array([math.cos(0.3), math.sin(0.3)]), atol=5e-3)
    assert ekf.state[YAW] == pytest.approx(0.3, abs=1e-6)
    assert ekf.state[VX] == pytest.approx(0.4, abs=1e-6) and abs(ekf.state[VY]) < 1e-6


def test_a_circular_drive_ends_where_it_should_through_the_wrap() -> None:
    # 1.25 turns of radius 2 m to the left: the yaw passes +pi twice, the rover ends at (R, R).
    v, omega = 0.5, 0.25
    radius, turns = v / omega, 1.25
    ekf = _drive(v, omega, turns * 2 * math.pi / omega)
    turned = omega * ekf.stamp  # the drive's last stamp is within a period of 1.25 turns
    assert turned == pytest.approx(2.5 * math.pi, abs=omega / 50)
    expected = radius * np.array([math.sin(turned), 1 - math.cos(turned)])
    np.testing.assert_allclose(ekf.state[[X, Y]], expected, atol=1e-2)
    np.testing.assert_allclose(ekf.state[[X, Y]], [radius, radius], atol=2e-2)
    assert ekf.state[YAW] == pytest.approx(wrap_angle(turned), abs=1e-6)
    assert ekf.state[YAW_RATE] == pytest.approx(omega, abs=1e-6)
    assert -math.pi < ekf.state[YAW] <= math.pi


def test_yaw_wraps_at_plus_and_minus_pi_the_short_way() -> None:
    ekf = EKF(EKFConfig(), state=[0, 0, -3.13, 0, 0, 0, 0, 0], covariance=np.eye(8), stamp=0.0)
    before = ekf.state[YAW]
    ekf.update(Measurement(0.0, ("yaw",), [3.13], [[1e-10]]))
    moved = wrap_angle(ekf.state[YAW] - before)
    assert moved == pytest.approx(-(2 * math.pi - 6.26), abs=1e-6)  # 0.0232 rad, through -pi
    assert abs(moved) == pytest.approx(0.0232, abs=1e-4)
    assert ekf.state[YAW] == pytest.approx(3.13, abs=1e-6)
    # The other way, half-way: equal variances meet at pi, not at 0.
    ekf = EKF(EKFConfig(), state=[0, 0, 3.1, 0, 0, 0, 0, 0], covariance=np.eye(8), stamp=0.0)
    ekf.update(Measurement(0.0, ("yaw",), [-3.1], [[1.0]]))
    assert abs(abs(ekf.state[YAW]) - math.pi) < 1e-9
    # The prediction wraps too: 3.1 rad turning at 0.1 rad/s for a second.
    ekf = EKF(EKFConfig(), state=[0, 0, 3.1, 0, 0, 0.1, 0, 0], stamp=0.0)
    ekf.predict(1.0)
    assert ekf.state[YAW] == pytest.approx(3.2 - 2 * math.pi)
    assert wrap_angle(math.pi) == math.pi and wrap_angle(-math.pi) == math.pi
    np.testing.assert_allclose(
        wrap_angles(np.array([-math.pi, 7.0, -7.0])), [math.pi, 7 - 2 * math.pi, 2 * math.pi - 7]
    )


def test_the_gate_rejects_an_outlier_and_accepts_its_neighbours() -> None:
    ekf = _filter(covariance=1.0, mahalanobis_threshold=3.0)
    rng = np.random.default_rng(1)
    r = np.diag([0.01, 0.01])
    answers = []
    for k in range(20):
        value = [5.0, 5.0] if k == 10 else list(rng.normal(0.0, 0.1, 2))
        predicted = copy.deepcopy(ekf)
        predicted.predict(float(k))
        answers.append(ekf.update(Measurement(float(k), ("x", "y"), value, r)))
        if k == 10:  # predicted to its stamp, then left as it was
            np.testing.assert_array_equal(ekf.state, predicted.state)
            np.testing.assert_array_equal(ekf.covariance, predicted.covariance)
    assert answers == [True] * 10 + [False] + [True] * 9
    # Without the gate (robot_localization's default) the same outlier is taken.
    ekf = _filter(covariance=1.0)
    assert ekf.update(Measurement(0.0, ("x", "y"), [5.0, 5.0], r)) and ekf.state[X] > 4.0


_OPERATIONS = st.lists(
    st.one_of(
        st.tuples(st.just("predict"), st.floats(0.0, 2.0)),
        st.tuples(
            st.just("update"),
            st.lists(st.integers(0, 7), min_size=1, max_size=8, unique=True),
            st.lists(st.floats(-10.0, 10.0), min_size=8, max_size=8),
            st.lists(st.floats(1e-6, 10.0), min_size=8, max_size=8),
            st.floats(-0.9, 0.9),
        ),
    ),
    min_size=1,
    max_size=30,
)


@settings(max_examples=150, deadline=None)
@given(operations=_OPERATIONS, speed=st.floats(-2.0, 2.0), turn=st.floats(-1.0, 1.0))
def test_the_covariance_stays_symmetric_positive_definite(operations: list, speed: float, turn: float) -> None:
    ekf = EKF(EKFConfig(), state=[0.0, 0.0, 1.0, speed, 0.0, turn, 0.1, 0.0], stamp=0.0)
    t = 0.0
    for op in operations:
        if op[0] == "predict":
            t += op[1]
            ekf.predict(t)
        else:
            _, indices, values, variances, correlation = op
            m = len(indices)
            sd = np.sqrt(variances[:m])
            corr = np.full((m, m), correlation) + np.eye(m) * (1 - correlation)
            corr = corr if np.all(np.linalg.eigvalsh(corr) > 1e-3) else np.eye(m)
            ekf.update(Measurement(t, indices, values[:m], corr * np.outer(sd, sd)))
        p = ekf.covariance
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(ekf.state))
        np.testing.assert_allclose(p, p.T, rtol=0, atol=1e-12 * max(1.0, np.abs(p).max()))
        assert np.linalg.eigvalsh(0.5 * (p + p.T)).min() > 0
        np.linalg.cholesky(p)
        assert -math.pi < ekf.state[YAW] <= math.pi


def test_a_bad_measurement_says_which_part_is_wrong() -> None:
    with pytest.raises(ParameterError, match="indices name 'z'"):
        Measurement(0.0, ("x", "z"), [0, 0], np.eye(2))
    with pytest.raises(ParameterError, match="indices must name each observed state once"):
        Measurement(0.0, (0, 0), [0, 0], np.eye(2))
    with pytest.raises(ParameterError, match="value must be 2 finite numbers"):
        Measurement(0.0, (0, 1), [0, np.nan], np.eye(2))
    with pytest.raises(ParameterError, match="covariance must be a finite"):
        Measurement(0.0, (0, 1), [0, 0], np.eye(3))
    with pytest.raises(ParameterError, match="symmetric"):
        Measurement(0.0, (0, 1), [0, 0], [[1.0, 0.5], [0.0, 1.0]])
    # A variance below robot_localization's floor is raised to it; a diagonal may be given alone.
    assert Measurement(0.0, ("yaw",), [0.0], [0.0]).covariance[0, 0] == 1e-9


# --- the config --------------------------------------------------------------------------------


def test_the_packaged_defaults_are_robot_localizations_and_the_dataclasss() -> None:
    config = EKFConfig.default()
    assert config == EKFConfig()
    assert config.process_noise == (0.05, 0.05, 0.06, 0.025, 0.025, 0.02, 0.01, 0.01)
    assert config.initial_covariance == (1e-9,) * len(STATE)
    assert config.mahalanobis_threshold is None  # inf in the file
    assert config.wheels_fuse == ("vx", "vy", "yaw_rate") and config.imu_fuse == ("yaw", "yaw_rate")
    assert EKFConfig.from_dict(config.to_dict()) == config
    # The file the package reads is the one in the source tree, and every key in it is a field.
    assert EKFConfig.from_dict(tomllib.loads(PACKAGED.read_text())) == config
    assert set(tomllib.loads(PACKAGED.read_text())) == set(config.to_dict())
    assert {k for t in tomllib.loads(PACKAGED.read_text()).values() for k in t} == {
        k for t in config.to_dict().values() for k in t
    }


def test_a_users_config_file_overrides_what_it_names(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(
        '[filter]\nmahalanobis_threshold = 3\ninitial_pose = "zero"\n'
        '[imu]\nrate_hz = inf\nfuse = ["yaw", "ax", "yaw_rate", "ay"]\n[gpr]\nstep_variance = 4e-4\n'
    )
    config = EKFConfig.load(path)
    assert config.mahalanobis_threshold == 3.0 and config.initial_pose == "zero"
    assert config.imu_rate_hz is None and config.imu_fuse == ("yaw", "yaw_rate", "ax", "ay")
    assert config.gpr_step_variance == 4e-4 and config.wheels_rate_hz == EKFConfig().wheels_rate_hz
    assert EKFConfig.from_dict(config.to_dict()) == config


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("[imu]\nrate = 50\n", "imu.rate", "is not a key of the EKF config's \\[imu\\] table"),
        ("[odom]\nrate_hz = 50\n", "odom", "is not a table of the EKF config"),
        ("[wheels]\nrate_hz = -1\n", "wheels.rate_hz", "must be a positive number"),
        ("[filter]\nprocess_noise = [1, 2]\n", "filter.process_noise", "must be 8 finite numbers"),
        ('[imu]\nfuse = ["yaw", "vx"]\n', "imu.fuse", "must name each of yaw, yaw_rate, ax, ay"),
        ("[gpr]\nuse_predicted_variance = 1\n", "gpr.use_predicted_variance", "must be True or False"),
    ],
)
def test_an_unknown_key_or_a_bad_value_is_refused_by_name(tmp_path: Path, text: str, key: str, problem: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=problem) as caught:
        EKFConfig.load(path)
    assert caught.value.parameter == key and str(path) in str(caught.value)


def test_a_config_file_that_is_not_toml_is_a_config_error(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("[imu\n")
    with pytest.raises(ConfigError, match="not a TOML file"):
        EKFConfig.load(path)
    with pytest.raises(ConfigError, match="cannot read"):
        EKFConfig.load(tmp_path / "missing.toml")


# --- whole runs on converted sequences ---------------------------------------------------------


def _site_of(path: Path) -> dict[str, str]:
    """The synthetic sites of the world a converted file came from (its manifest, by source_root)."""
    with open_sequence(path) as f:
        raw = Path(f.attrs["source_root"]).parent
    return {s.name: s.site for s in load_manifest(raw / "manifest.json").sequences}  # type: ignore[misc]


@pytest.fixture(scope="module")
def sand(h5_world: Path) -> Path:
    """A converted 40 s sequence on sand, where the wheels slip."""
    files = sorted(h5_world.glob("*.h5"))
    site_of = _site_of(files[0])
    return next(p for p in files if site_of[p.stem] == "sand")


@pytest.fixture(scope="module")
def oracle_predictions(h5_world: Path, sand: Path) -> WindowPredictions:
    from marslgpr_data import SequenceDataset
    from marslgpr_data.baselines.wheels import oracle

    (predictions,) = oracle(SequenceDataset(h5_world, sequences=[sand.stem], filters=None))
    return predictions


@pytest.fixture(scope="module")
def without_wheels(sand: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same sequence converted again with a rig description that names no wheels."""
    from marslgpr_data.convert import convert

    with open_sequence(sand) as f:
        raw = Path(f.attrs["source_root"]).parent
    text = default_topics_path().read_text()
    start = text.index("[roles.wheels]")
    topics = tmp_path_factory.mktemp("rig") / "no-wheels.toml"
    topics.write_text(text[:start] + text[text.index("[roles.odom]") :])
    dest = tmp_path_factory.mktemp("no-wheels")
    (result,) = convert(raw, dest, topics=topics, sequences=[sand.stem], checksums=False)
    assert result.status == "converted", result.message
    return dest / sand.name


def _reference(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open_sequence(path) as f:
        return f.read("aligned/position")[:, :2], f.read("aligned/valid")


def _final_error(path: Path, position: np.ndarray) -> float:
    reference, valid = _reference(path)
    last = int(np.flatnonzero(valid)[-1])
    return float(np.linalg.norm(position[last] - reference[last]))


def test_a_run_gives_one_state_per_gpr_stamp_from_the_reference_start(sand: Path) -> None:
    trajectory = run_ekf(sand)
    with open_sequence(sand) as f:
        stamps, yaw = f.read("gpr/stamps"), f.read("aligned/yaw")
        wheel_rows, imu_rows = f.length("wheels/stamps"), f.length("imu/stamps")
    reference, valid = _reference(sand)
    first = int(np.argmax(valid))
    assert trajectory.streams == ("wheels", "imu") and trajectory.sequence == sand.stem
    np.testing.assert_array_equal(trajectory.stamps, stamps)
    assert trajectory.position.shape == (stamps.size, 2) and trajectory.covariance.shape == (stamps.size, 3, 3)
    np.testing.assert_allclose(trajectory.position[first], reference[first], atol=1e-6)  # the filter starts there
    assert trajectory.yaw[first] == pytest.approx(wrap_angle(yaw[first]), abs=1e-3)
    assert np.isnan(trajectory.position[:first]).all()
    assert np.all(np.linalg.eigvalsh(trajectory.covariance[first:]) > 0)
    # The 50 Hz wheels and 200 Hz IMU, averaged at the default 10 Hz, all fused (no gate).
    duration = stamps[-1] - stamps[0]
    for name, rows in (("wheels", wheel_rows), ("imu", imu_rows)):
        assert trajectory.rejected[name] == 0
        assert abs(trajectory.accepted[name] - 10 * duration) <= 2 < rows - 10 * duration
    # Dead reckoning on sand: the wheels overstate the distance, but the rover went somewhere near.
    moved = np.linalg.norm(reference[valid][-1] - reference[first])
    assert 0 < _final_error(sand, trajectory.position) < moved


def test_a_reference_that_starts_late_starts_the_filter_there(sand: Path, tmp_path: Path) -> None:
    """The start pose and the IMU's heading are taken at the same stamp: the reference's first."""
    import shutil

    import h5py

    late = tmp_path / sand.name
    shutil.copy(sand, late)
    with h5py.File(late, "r+") as f:
        f["aligned/valid"][:20] = False
    trajectory, whole = run_ekf(late), run_ekf(sand)
    reference, _ = _reference(late)
    assert np.isnan(trajectory.position[:20]).all() and np.isnan(trajectory.yaw[:20]).all()
    assert np.isnan(trajectory.covariance[:20]).all() and np.all(np.linalg.eigvalsh(trajectory.covariance[20:]) > 0)
    np.testing.assert_allclose(trajectory.position[20], reference[20], atol=1e-6)
    with open_sequence(late) as f:
        assert trajectory.yaw[20] == pytest.approx(wrap_angle(f.read("aligned/yaw")[20]), abs=1e-3)
    # from there on it is a run from that pose, not the whole run shifted
    assert not np.allclose(trajectory.position[20:], whole.position[20:])


def test_the_oracle_gpr_beats_the_slipping_wheels(sand: Path, oracle_predictions: WindowPredictions) -> None:
    assert _site_of(sand)[sand.stem] == "sand"
    wheels_imu = run_ekf(sand, streams=("wheels", "imu"))
    gpr = run_ekf(sand, predictions=oracle_predictions)
    assert gpr.streams == ("wheels", "imu", "gpr")
    with open_sequence(sand) as f:
        steps = f.read("aligned/displacement")
    assert (
        gpr.accepted["gpr"] == np.isfinite(gpr_steps(sand, oracle_predictions)).sum() > 0.8 * np.isfinite(steps).sum()
    )
    with_gpr, without = _final_error(sand, gpr.position), _final_error(sand, wheels_imu.position)
    assert with_gpr < 0.5 * without, (with_gpr, without)
    reference, valid = _reference(sand)
    rmse = [np.sqrt(np.mean(np.sum((t.position[valid] - reference[valid]) ** 2, axis=1))) for t in (gpr, wheels_imu)]
    assert rmse[0] < rmse[1]
    # The same predictions from their file give the same run.
    with open_sequence(sand) as f:
        stamped = with_stamps(oracle_predictions, f.read("gpr/stamps"))
    path = write_predictions(sand.parent.parent / f"oracle-{sand.stem}.h5", stamped, model="oracle", config={})
    np.testing.assert_array_equal(run_ekf(sand, predictions=path).position, gpr.position)


def gpr_steps(path: Path, predictions: WindowPredictions) -> np.ndarray:
    measurements = sequence_measurements(path, predictions=predictions, streams=("gpr",), config=EKFConfig())
    assert measurements.gpr is not None
    return measurements.gpr.step[1:]


def test_a_file_without_wheels_runs_with_the_imu_and_the_gpr(
    sand: Path, without_wheels: Path, oracle_predictions: WindowPredictions
) -> None:
    with open_sequence(without_wheels) as f:
        assert "wheels" not in f.streams and "imu" in f.streams
    trajectory = run_ekf(without_wheels, predictions=oracle_predictions)
    assert trajectory.streams == ("imu", "gpr") and set(trajectory.accepted) == {"imu", "gpr"}
    assert _final_error(without_wheels, trajectory.position) < 0.5 * _final_error(sand, run_ekf(sand).position)
    assert run_ekf(without_wheels, streams=("imu",)).streams == ("imu",)
    with pytest.raises(DataError, match="holds no wheels stream"):
        run_ekf(without_wheels, streams=("wheels", "imu"))


def test_streams_and_predictions_that_do_not_fit_are_refused(sand: Path, oracle_predictions: WindowPredictions) -> None:
    with pytest.raises(ParameterError, match="predictions are needed for the gpr stream"):
        run_ekf(sand, streams=("imu", "gpr"))
    with pytest.raises(ParameterError, match="streams must name each of"):
        run_ekf(sand, streams=("imu", "odom"))
    other = WindowPredictions("another", oracle_predictions.starts, oracle_predictions.prediction, 9)
    with pytest.raises(ParameterError, match="are of sequence 'another'"):
        run_ekf(sand, predictions=other)
    shifted = WindowPredictions(sand.stem, oracle_predictions.starts, oracle_predictions.prediction, 9)
    with open_sequence(sand) as f:
        shifted = with_stamps(shifted, f.read("gpr/stamps") + 0.5)
    with pytest.raises(ParameterError, match=r"not .*gpr/stamps"):
        run_ekf(sand, predictions=shifted)
    with pytest.raises(ParameterError, match="carry no variance"):
        run_ekf(sand, predictions=oracle_predictions, config=EKFConfig(gpr_use_predicted_variance=True))


@pytest.fixture(scope="module")
def twisty(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A converted 40 s sequence on sand of short drives, turns in place and reversing."""
    from marslgpr_data.convert import convert

    raw = tmp_path_factory.mktemp("twisty") / "raw"
    drive = DriveProfile(cruise_s=(3.0, 6.0), reverse_s=(3.0, 5.0), segment_weights=(0.1, 0.4, 0.4, 0.1))
    synthesize(raw, sequences=1, sites=["sand"], config=SynthConfig(duration_s=40.0, drive=drive), seed=4)
    (result,) = convert(raw, raw.parent / "h5", checksums=False)
    assert result.status == "converted", result.message
    (path,) = (raw.parent / "h5").glob("*.h5")
    return path


def test_exact_gpr_steps_follow_turns_and_reversing(twisty: Path) -> None:
    # Windows of one step each holding the reference's own step: no overlap-add smearing (on
    # such short drives the 9-step oracle's smearing costs more than the wheels' slip).
    with open_sequence(twisty) as f:
        steps = f.read("aligned/displacement")
    assert (steps[1:] < -0.01).any()  # it reverses
    exact = WindowPredictions(twisty.stem, np.arange(steps.size - 1), steps[1:], 1)
    gpr, wheels_imu = run_ekf(twisty, predictions=exact), run_ekf(twisty)
    assert gpr.accepted["gpr"] == np.isfinite(steps[1:]).sum()
    reference, valid = _reference(twisty)
    errors = [np.linalg.norm(t.position[valid] - reference[valid], axis=1) for t in (gpr, wheels_imu)]
    assert errors[0].max() < 0.1 and errors[0].max() < 0.5 * errors[1].max()


def test_the_step_variance_rises_in_turns_and_can_come_from_the_model(
    sand: Path, twisty: Path, oracle_predictions: WindowPredictions
) -> None:
    config = EKFConfig()
    with open_sequence(twisty) as f:
        rows = f.length("gpr/stamps")
    steps = WindowPredictions(twisty.stem, np.arange(rows - 1), np.full(rows - 1, 0.05), 1)
    gpr = sequence_measurements(twisty, predictions=steps, config=config).gpr
    assert gpr is not None
    np.testing.assert_array_equal(
        gpr.variance, np.where(gpr.turning, config.gpr_step_variance * config.gpr_turn_factor, config.gpr_step_variance)
    )
    # The truth: every GPR stamp well inside a turn in place is flagged, no straight cruise is.
    truth = load_truth(_raw_root(twisty), twisty.stem)
    segment = np.interp(gpr.stamps, truth["stamp"], truth["segment"].astype(float))
    omega = np.interp(gpr.stamps, truth["stamp"], truth["omega"])
    in_turn = (segment == 2) & (np.abs(omega) > 0.3)
    straight = (segment == 1) & (np.abs(omega) < 0.05)
    assert in_turn.sum() >= 5 and gpr.turning[in_turn].all()
    assert straight.sum() >= 5 and not gpr.turning[straight].any()
    # A heteroscedastic model's variances: v / n² a step, the mean over the windows that cover
    # it (not divided by their number: overlapping windows share their errors).
    n, starts, metres = oracle_predictions.span, oracle_predictions.starts, oracle_predictions.prediction
    v = np.where(np.arange(starts.size) % 2, 0.09, 0.36)
    heteroscedastic = WindowPredictions(sand.stem, starts, metres, n, variance=v)
    mine = EKFConfig(gpr_use_predicted_variance=True)
    gpr = sequence_measurements(sand, predictions=heteroscedastic, config=mine).gpr
    assert gpr is not None and not gpr.turning.any()
    expected = np.full(gpr.stamps.size, np.nan)
    for t in range(1, gpr.stamps.size):
        cover = (starts + 1 <= t) & (t <= starts + n) & np.isfinite(metres)
        if cover.any():
            expected[t] = v[cover].mean() / n**2
    covered = np.isfinite(expected)
    assert covered.sum() > 0.8 * covered.size
    np.testing.assert_allclose(gpr.variance[covered], expected[covered], rtol=1e-12)
    np.testing.assert_array_equal(gpr.variance[~covered], mine.gpr_step_variance)


def _raw_root(path: Path) -> Path:
    with open_sequence(path) as f:
        return Path(f.attrs["source_root"]).parent


def test_the_imu_is_averaged_and_made_relative_to_the_start(sand: Path) -> None:
    every = sequence_measurements(sand, streams=("imu",), config=EKFConfig(imu_rate_hz=None, imu_relative=False))
    averaged = sequence_measurements(sand, streams=("imu",), config=EKFConfig(imu_rate_hz=50.0))
    (raw,), (fifty,) = every.streams, averaged.streams
    with open_sequence(sand) as f:
        stamps, yaw = f.read("gpr/stamps"), f.read("imu/yaw")
        inside = f.read("imu/stamps")
    inside = (inside >= stamps[0]) & (inside <= stamps[-1])
    assert len(raw) == inside.sum() and raw.indices == (YAW, YAW_RATE)
    np.testing.assert_allclose(raw.values[:, 0], wrap_angles(yaw[inside]))
    assert abs(len(fifty) - 50 * (stamps[-1] - stamps[0])) <= 2
    assert np.all(np.diff(fifty.stamps) > 0.01)  # bins of 1/50 s, each stamped at its mean
    # Relative: the IMU's yaw at the first GPR stamp is the initial yaw (the reference's).
    first = np.interp(stamps[0], fifty.stamps, np.unwrap(fifty.values[:, 0]))
    assert wrap_angle(first - averaged.initial_state[YAW]) == pytest.approx(0.0, abs=2e-3)
    # Its measurements go through EKF.update one by one as well.
    ekf = EKF(EKFConfig(), state=averaged.initial_state, stamp=float(stamps[0]))
    assert all(ekf.update(m) for m in list(fifty)[:50]) and ekf.stamp == fifty.stamps[49]


def test_a_run_needs_no_torch(sand: Path) -> None:
    code = (
        "import sys; from marslgpr_data.baselines.ekf import run_ekf; "
        f"t = run_ekf({str(sand)!r}); "
        "print(len(t), sorted(m for m in ('torch', 'marslgpr_data.datasets') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split(maxsplit=1)[1].strip() == "[]" and int(out.split()[0]) > 0
