"""MuJoCo as an independent plant engine (plant.engine: mujoco), checked against the project's own RK4.

The yardsticks come from outside the code under test: MuJoCo's own URDF compiler and dynamics, the rk4
engine (Pinocchio's ABA), hand-computed inertias, and the physics of a limit stop and of dry friction.
"""
import functools
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

import helpers
from vsc_ros import scenarios
from vsc_ros.analysis.metrics import result_metrics
from vsc_ros.bench.plant import relative_metric_difference
from vsc_ros.core.models import make_arm, urdf_path
from vsc_ros.core.models.pinocchio_arm import PinocchioArm, read_urdf_armature
from vsc_ros.core.models.puma560 import puma560_urdf
from vsc_ros.core.models.uncertainty import balanced_inertia
from vsc_ros.core.simulation import make_integrator

ENV = helpers.without_domain_id()  # each run reserves a free domain

#: the arms MuJoCo takes, with the override each needs (the same on both engines)
ARMS = [("tvsc_two_link_urdf", []), ("ivsc_puma560", ["puma560.inertia_reference=com"]),
        ("ivsc_puma560_armstrong", ["plant.balance_inertia=true"])]
#: the papers' closed-loop scenarios on those arms
PAPER_SCENARIOS = ARMS + [("ivsc_puma560_loaded", ["puma560.inertia_reference=com"]),
                          ("ivsc_puma560_armstrong_loaded", ["plant.balance_inertia=true"])]

vsc = functools.partial(helpers.vsc, timeout=300, env=ENV)


def params_of(name, overrides, engine):
    return scenarios.apply_overrides(scenarios.load(name), list(overrides) + [f"plant.engine={engine}"])


def fall(plant, engine, seconds=1.0, substeps=1, q0=0.3, **options):
    integrator = make_integrator(plant, engine, control_period=1e-3, substeps=substeps,
                                 initial_position=np.full(plant.n_joints, q0), **options)
    q = []
    for _ in range(int(round(seconds / 1e-3))):
        integrator.advance(np.zeros(plant.n_joints))
        q.append(integrator.q.copy())
    return np.array(q)


@pytest.mark.parametrize("name, overrides", ARMS)
@pytest.mark.parametrize("substeps", [1, 4])
def test_zero_effort_fall_agrees_with_rk4(name, overrides, substeps):
    plant = scenarios.build_arm(params_of(name, overrides, "rk4"), nominal=False)
    rk4, on_mujoco = fall(plant, "rk4", substeps=substeps), fall(plant, "mujoco", substeps=substeps)
    assert np.max(np.abs(rk4[-1] - 0.3)) > 0.5  # it really fell: a stuck engine would not agree
    assert np.max(np.abs(on_mujoco - rk4)) <= 1e-9  # issue target 1e-6; measured about 1e-14


@pytest.mark.parametrize("name, overrides", PAPER_SCENARIOS)
def test_closed_loop_metrics_agree_with_rk4(name, overrides):
    results = {engine: scenarios.run_simulation(scenarios.build(params_of(name, overrides, engine)))
               for engine in ("rk4", "mujoco")}
    assert np.max(np.abs(results["mujoco"].q - results["rk4"].q)) <= 1e-9
    assert relative_metric_difference(result_metrics(results["rk4"]), result_metrics(results["mujoco"])) <= 1e-4


def _mujoco_from_urdf_file(path):
    """The arm as MuJoCo's own URDF compiler reads it (Pinocchio is not involved), armature added."""
    model = mujoco.MjModel.from_xml_path(str(path))
    armature = read_urdf_armature(path)
    for j in range(model.njnt):
        model.dof_armature[model.jnt_dofadr[j]] = armature.get(model.joint(j).name, 0.0)
    return model


@pytest.mark.parametrize("which", ["two_link", "puma560_com"])
def test_mujoco_reads_the_urdf_as_pinocchio_does(which, tmp_path):
    """The MuJoCo engine's model comes from Pinocchio's reading of the URDF: MuJoCo's own reading of the same
    file gives the same M(q) and h + g, so a shared URDF-parsing error would show here."""
    if which == "two_link":
        path = urdf_path("two_link")
    else:
        path = tmp_path / "puma560_com.urdf"
        path.write_text(puma560_urdf(inertia_reference="com"))
    arm = PinocchioArm.from_urdf(path)
    model = _mujoco_from_urdf_file(path)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v = rng.uniform(-3, 3, arm.n_joints), rng.uniform(-3, 3, arm.n_joints)
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_forward(model, data)
        M = np.zeros((arm.n_joints, arm.n_joints))
        mujoco.mj_fullM(model, data, M)
        assert np.allclose(M, arm.mass_matrix(q), rtol=0, atol=1e-12)
        assert np.allclose(data.qfrc_bias, arm.bias(q, v), rtol=0, atol=1e-11)


def test_balanced_inertia_by_hand():
    """Corke's link 3 (principal moments 0.066, 0.086, 0.0125): 0.066 + 0.0125 < 0.086 by 0.0075, so the two
    smaller moments rise by 0.00375 (+ 1e-9 x 0.086): 0.06975, 0.01625."""
    import pinocchio as pin

    body = pin.Inertia(4.8, np.array([-0.0203, -0.0141, 0.070]), np.diag([0.066, 0.086, 0.0125]))
    balanced = balanced_inertia(body)
    margin = 1e-9 * 0.086
    assert np.allclose(balanced.inertia, np.diag([0.06975 + margin, 0.086, 0.01625 + margin]), rtol=0, atol=1e-15)
    assert balanced.mass == 4.8 and np.array_equal(balanced.lever, body.lever)
    physical = pin.Inertia(2.0, np.zeros(3), np.diag([0.01, 0.5, 0.5]))
    assert np.array_equal(balanced_inertia(physical).inertia, physical.inertia)


def test_regularised_root_body_changes_nothing():
    """Corke's link 1 (m = 0, I about the hinge only) is regularised in MuJoCo only; with the other links as
    they are on both engines the fall agrees: the regularisation is exact."""
    plant = scenarios.build_arm(params_of("ivsc_puma560_armstrong", ["plant.balance_inertia=true"], "rk4"),
                                nominal=False)
    assert plant.model.inertias[1].mass == 0.0  # the rk4 plant keeps link 1 massless
    assert np.max(np.abs(fall(plant, "mujoco", 0.5) - fall(plant, "rk4", 0.5))) <= 1e-9


def one_line_error(*args):
    result = vsc("simulate", *args, "--duration", "0.01", timeout=120)
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_link_frame_puma_is_refused_with_mujocos_reason():
    line = one_line_error("ivsc_puma560", "--set", "plant.engine=mujoco")
    assert "inertia must have positive eigenvalues" in line and "puma_joint2" in line
    assert "puma560.inertia_reference: com" in line


def test_corke_puma_without_balancing_is_refused_naming_the_fix():
    line = one_line_error("ivsc_puma560_armstrong", "--set", "plant.engine=mujoco")
    assert "A + B >= C" in line and "puma_joint3" in line and "plant.balance_inertia: true" in line


def test_printed_two_link_arm_is_refused():
    line = one_line_error("tvsc_two_link", "--set", "plant.engine=mujoco")
    assert "two_link_urdf" in line


def test_joint_limits_only_on_mujoco_when_asked(tmp_path):
    """A URDF whose joint 1 stops at -0.5 rad: a limited MuJoCo joint stops the fall there (soft constraint:
    a few mrad into it), an unlimited one and the rk4 engine let it fall on."""
    text = urdf_path("two_link").read_text().replace('lower="-6.283185307179586"', 'lower="-0.5"', 1)
    path = tmp_path / "limited.urdf"
    path.write_text(text)
    plant = PinocchioArm.from_urdf(path)
    limited = fall(plant, "mujoco", q0=0.0, joint_limits=True)
    assert limited[:, 0].min() > -0.5 - 0.05 and limited[-1, 0] < -0.45
    assert fall(plant, "mujoco", q0=0.0)[:, 0].min() < -1.0
    assert fall(plant, "rk4", q0=0.0)[:, 0].min() < -1.0
    line = one_line_error("tvsc_two_link_urdf", "--set", "plant.joint_limits=true")
    assert "plant.joint_limits acts only with plant.engine mujoco" in line


def test_viscous_friction_is_joint_damping_and_coulomb_is_frictionloss():
    """b q_dot is MuJoCo's joint damping (the engines agree); dry friction f_c above the gravity torque holds
    MuJoCo's arm (frictionloss; a soft constraint: it creeps, measured about 0.02 rad/s), which without it falls.
    (The rk4 engine's f_c sgn(q_dot) holds it too, by chattering about q_dot = 0: the two models differ.)"""
    params = params_of("tvsc_two_link_urdf", ["plant.viscous_friction=[2,1]"], "rk4")
    plant = scenarios.build_arm(params, nominal=False)
    assert np.max(np.abs(fall(plant, "mujoco") - fall(plant, "rk4"))) <= 1e-9
    # at q = 0 (horizontal) gravity needs 17.658 + 5.886 = 23.5 N m at joint 1 and 5.886 N m at joint 2
    held = scenarios.build_arm(params_of("tvsc_two_link_urdf", ["plant.coulomb_friction=[40,15]"], "rk4"),
                               nominal=False)
    assert np.max(np.abs(fall(held, "mujoco", q0=0.0))) < 0.05
    assert np.max(np.abs(fall(make_arm("two_link_urdf"), "mujoco", q0=0.0))) > 0.5
    model = make_integrator(held, "mujoco").models[0]
    assert np.array_equal(model.dof_frictionloss, [40.0, 15.0]) and np.array_equal(model.dof_damping, [0.0, 0.0])


def test_batch_rows_are_the_single_mujoco_runs():
    """Each row its own MjModel and MjData. Not bit for bit: in a batch the nominal row's inertias pass through
    the uncertainty layer's frame round trip (1 ulp), which MuJoCo's compiler then diagonalises (measured
    7e-15 N m on the effort)."""
    base = params_of("ivsc_puma560_armstrong", ["plant.balance_inertia=true"], "mujoco")
    rows = [scenarios.apply_overrides(base, extra) for extra in
            (["mass_scale=[1,1,2]"], ["viscous_friction=[0,3,0]", "initial_position_deg=[0,5,0]"], [])]
    batch = scenarios.run_simulation(scenarios.build_batch(rows), 0.3)
    for b, row in enumerate(rows):
        single = scenarios.run_simulation(scenarios.build(row), 0.3)
        assert np.allclose(batch.q[:, b], single.q, rtol=0, atol=1e-12)
        assert np.allclose(batch.effort[:, b], single.effort, rtol=0, atol=1e-9)
    assert np.max(np.abs(batch.q[:, 0] - batch.q[:, 2])) > 1e-4  # the rows really are different plants


def test_effort_limits_are_the_actuators_control_ranges():
    plant = make_arm("two_link_urdf")
    integrator = make_integrator(plant, "mujoco", effort_limits=[5.0, 0.0])
    model = integrator.models[0]
    assert list(model.actuator_ctrllimited) == [1, 0]
    assert np.array_equal(model.actuator_ctrlrange[0], [-5.0, 5.0])
    assert np.array_equal(integrator.clip(np.array([9.0, 300.0])), [5.0, 300.0]) and integrator.limited_count == 1
    integrator.set_effort_limits([1.0, 2.0])
    assert list(model.actuator_ctrllimited) == [1, 1] and np.array_equal(model.actuator_ctrlrange[1], [-2.0, 2.0])


@pytest.mark.ros
def test_ros_run_with_the_mujoco_plant_is_recorded_and_analysed(tmp_path):
    """Real nodes over DDS (a free domain, loopback): lockstep on MuJoCo equals simulate on MuJoCo, and with
    dry friction (where the engines differ) not simulate on rk4: the node's plant really is MuJoCo."""
    sets = ["--set", "plant.engine=mujoco", "--set", "plant.coulomb_friction=[3,3]"]
    run = vsc("run", "tvsc_two_link_urdf", "--duration", "0.3", "--out", str(tmp_path / "bag"), "--json",
              "--no-figures", *sets)
    assert run.returncode == 0, run.stderr
    ros = json.loads(run.stdout)
    simulated = json.loads(vsc("simulate", "tvsc_two_link_urdf", "--duration", "0.3", "--json", *sets).stdout)
    rk4 = json.loads(vsc("simulate", "tvsc_two_link_urdf", "--duration", "0.3", "--json",
                         "--set", "plant.coulomb_friction=[3,3]").stdout)
    assert relative_metric_difference(ros["joints"], simulated["joints"]) <= 1e-6
    assert relative_metric_difference(rk4["joints"], simulated["joints"]) > 1e-3
    analysed = vsc("analyze", ros["bag"], "--out", str(tmp_path / "analysis"), "--json")
    assert analysed.returncode == 0, analysed.stderr
    report = json.loads(analysed.stdout)
    assert relative_metric_difference(report["joints"], simulated["joints"]) <= 1e-6
    from rosbags.highlevel import AnyReader  # the recording read back by an independent reader

    with AnyReader([Path(ros["bag"])]) as reader:
        info = [c for c in reader.connections if c.topic == "/run_info"]
        (connection, _, raw), = list(reader.messages(connections=info))
        assert json.loads(reader.deserialize(raw, connection.msgtype).data)["plant.engine"] == "mujoco"


def test_bad_values_are_divergence_not_a_silent_reset(capfd):
    """MuJoCo answers a NaN or huge control with zero control, and a huge acceleration with a reset to q0 (a
    warning on stdout): the engine reports both as divergence instead, as the rk4 engine reports a NaN state."""
    arm = make_arm("two_link_urdf")
    single = make_integrator(arm, "mujoco", effort_limits=[0.0, 0.0])
    with pytest.raises(FloatingPointError, match="diverged"):
        single.advance(np.array([np.nan, 0.0]))
    batch = make_integrator(PinocchioArm.stack([arm, arm]), "mujoco", effort_limits=[0.0, 0.0])
    for _ in range(3):
        batch.advance(np.array([[1e300, 0.0], [0.0, 0.0]]))
    assert batch.diverged_at[0] == 0.0 and np.isnan(batch.diverged_at[1])
    assert np.array_equal(batch.q[0], [0.0, 0.0]) and batch.q[1, 0] < 0  # row 0 frozen, row 1 falls on
    blown_up = make_integrator(arm, "mujoco", effort_limits=[0.0, 0.0], initial_velocity=[1e12, 0.0])
    with pytest.raises(FloatingPointError):
        blown_up.advance(np.zeros(2))
    assert "WARNING" not in capfd.readouterr().out  # MuJoCo's own print is silenced: one report, ours


def test_payload_body_by_hand_on_both_engines():
    """A 1 kg payload with moments 0.05 kg m^2 at the end of link 2 (0.6 m), arm stretched (q = 0): by hand
    (parallel axes, 1.2 m and 0.6 m from joints 1 and 2) M gains [[1.44 + 0.05, 0.72 + 0.05], [., 0.36 + 0.05]]."""
    sets = ["plant.payload_mass=1", "plant.payload_position=[0.6,0,0]", "plant.payload_inertia=[0.05,0.05,0.05]"]
    params = params_of("tvsc_two_link_urdf", sets, "mujoco")
    plant, nominal = scenarios.build_arm(params, nominal=False), scenarios.build_arm(params, nominal=True)
    expected = nominal.mass_matrix(np.zeros(2)) + np.array([[1.49, 0.77], [0.77, 0.41]])
    assert np.allclose(plant.mass_matrix(np.zeros(2)), expected, rtol=0, atol=1e-12)
    integrator = make_integrator(plant, "mujoco")
    model, data = integrator.models[0], integrator.datas[0]
    mujoco.mj_forward(model, data)
    M = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, M)
    assert np.allclose(M, expected, rtol=0, atol=1e-12)
    assert np.max(np.abs(fall(plant, "mujoco") - fall(plant, "rk4"))) <= 1e-9


@pytest.mark.parametrize("sets, reason", [
    (["plant.payload_mass=1", "plant.payload_inertia=[0.01,0.01,0.05]"], "A + B >= C"),
    (["plant.payload_inertia=[0.05,0.05,0.05]"], "needs plant.payload_mass > 0"),
])
def test_a_payload_that_is_no_rigid_body_is_refused(sets, reason):
    args = [item for s in sets for item in ("--set", s)]
    assert reason in one_line_error("tvsc_two_link_urdf", *args)


def test_payload_inertia_acts_only_on_arms_with_link_frames():
    line = one_line_error("tvsc_two_link", "--set", "plant.payload_inertia=[0.05,0.05,0.05]")
    assert "plant.payload_inertia acts only with arm" in line


def test_montecarlo_runs_on_mujoco(tmp_path):
    """A real Dask study on the MuJoCo plant: each sample's metrics are those of a one-off MuJoCo simulation of
    its plant, and with dry friction (where the engines differ) not those of the rk4 engine."""
    result = vsc("montecarlo", "tvsc_two_link_urdf", "--samples", "3", "--seed", "5", "--duration", "0.3",
                 "--set", "plant.engine=mujoco", "--vary", "coulomb_friction[1]=uniform(1,4)",
                 "--vary", "payload_mass=uniform(0,2)", "--workers", "1", "--no-figures",
                 "--out", str(tmp_path / "mc"), "--json", timeout=600)
    assert result.returncode == 0, result.stderr
    runs = json.loads(result.stdout)["runs"]
    assert len(runs) == 3
    for run in runs:
        values = run["parameters"]
        point = [f"plant.coulomb_friction=[{values['plant.coulomb_friction[1]']!r},0]",
                 f"plant.payload_mass={values['plant.payload_mass']!r}", "duration=0.3"]
        engines = {engine: result_metrics(scenarios.run_simulation(scenarios.build(
            params_of("tvsc_two_link_urdf", point, engine)))) for engine in ("mujoco", "rk4")}
        study = [{k: v for k, v in joint.items() if k in engines["mujoco"][0]} for joint in run["joints"]]
        assert relative_metric_difference(study, engines["mujoco"]) <= 1e-9
        assert relative_metric_difference(study, engines["rk4"]) > 1e-6
