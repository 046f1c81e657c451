"""Top-K metrics against hand-computed cases, both conventions, torch and numpy inputs."""

import numpy as np
import pytest
import torch

from peft_motion.metrics import average_rounds, min_ade_k, min_fde_k, min_joint_ade_fde_k, topk_displacement_errors


# One agent, K=2, T=2. gt goes (0,0) -> (10,0).
# sample 0: (0,0),(10,4): errors 0, 4 -> ADE 2, last point 4 off; its sampled goal (10,3) is 3 off.
# sample 1: (6,0),(10,0): errors 6, 0 -> ADE 3, last point exact;  its sampled goal (10,0.5) is 0.5 off.
GT = np.array([[[0.0, 0.0], [10.0, 0.0]]])
PRED = np.array([[[[0.0, 0.0], [10.0, 4.0]], [[6.0, 0.0], [10.0, 0.0]]]])
GOALS = np.array([[[10.0, 3.0], [10.0, 0.5]]])


def test_authors_convention_picks_best_sample_separately_for_ade_and_fde():
    assert min_ade_k(PRED, GT) == pytest.approx([2.0])
    assert min_fde_k(GOALS, GT[:, -1]) == pytest.approx([0.5])


def test_min_fde_k_takes_min_ade_ks_whole_trajectories_and_compares_their_final_steps():
    assert min_fde_k(PRED, GT) == pytest.approx([0.0])  # sample 1's last point is exact
    assert min_fde_k(torch.from_numpy(PRED), torch.from_numpy(GT)).tolist() == pytest.approx([0.0])
    assert min_fde_k(PRED, GT, pixel_scale=2.0) == pytest.approx(min_fde_k(PRED[:, :, -1], GT[:, -1], pixel_scale=2.0))
    with pytest.raises(ValueError, match=r"gt: expected shape \(B, T, 2\)"):
        min_fde_k(PRED, GT[:, -1])
    with pytest.raises(ValueError, match="disagree"):
        min_fde_k(PRED, GT[:, :1])


def test_joint_convention_reports_fde_of_the_best_ade_sample_and_differs_from_authors():
    ade, fde = min_joint_ade_fde_k(PRED, GT)
    assert ade == pytest.approx([2.0])
    assert fde == pytest.approx([4.0])
    assert fde[0] != pytest.approx(min_fde_k(GOALS, GT[:, -1])[0])


def test_pixel_scale_per_agent_converts_to_original_units():
    pred = np.concatenate([PRED, PRED])
    gt = np.concatenate([GT, GT])
    assert min_ade_k(pred, gt, pixel_scale=np.array([4.0, 1.0])) == pytest.approx([8.0, 2.0])
    assert min_fde_k(np.concatenate([GOALS, GOALS]), gt[:, -1], pixel_scale=2.0) == pytest.approx([1.0, 1.0])


def test_torch_in_torch_out_numpy_in_numpy_out():
    out_np = min_ade_k(PRED, GT)
    out_t = min_ade_k(torch.tensor(PRED), torch.tensor(GT))
    assert isinstance(out_np, np.ndarray) and isinstance(out_t, torch.Tensor)
    np.testing.assert_allclose(out_t.numpy(), out_np)


def test_topk_displacement_errors_names_metrics_by_k():
    errors = topk_displacement_errors(PRED, GOALS, GT)
    assert set(errors) == {"min_ade_2", "min_fde_2", "min_joint_ade_2", "min_joint_fde_2"}
    assert errors["min_fde_2"] == pytest.approx([0.5])
    assert errors["min_joint_fde_2"] == pytest.approx([4.0])


def test_average_rounds_means_over_agents_then_rounds():
    rounds = [{"a": np.array([1.0, 3.0])}, {"a": np.array([5.0, 7.0])}]
    assert average_rounds(rounds) == {"a": pytest.approx(4.0)}
    with pytest.raises(ValueError, match="same metrics"):
        average_rounds([{"a": np.ones(1)}, {"b": np.ones(1)}])


@pytest.mark.parametrize(
    "pred, gt, message",
    [
        (PRED[0], GT, r"pred: expected shape \(B, K, T, 2\)"),
        (PRED, GT[:, :1], "disagree"),
        (PRED[..., :1], GT, "pred: expected shape"),
    ],
)
def test_shape_errors_name_the_argument(pred, gt, message):
    with pytest.raises(ValueError, match=message):
        min_ade_k(pred, gt)


def test_non_array_input_is_rejected():
    with pytest.raises(TypeError, match="pred"):
        min_ade_k([[1, 2]], GT)


def test_constant_velocity_extrapolates_the_last_step_and_fans_k_guesses():
    from peft_motion.baselines import constant_velocity

    observed = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [3.0, 1.0]]])
    one = constant_velocity(observed, pred_len=3)
    torch.testing.assert_close(one, torch.tensor([[[[5.0, 2.0], [7.0, 3.0], [9.0, 4.0]]]]))
    fan = constant_velocity(observed, pred_len=3, num_samples=20, angle_spread=30, speed_spread=0.5)
    assert fan.shape == (1, 20, 3, 2)
    assert any(torch.allclose(guess, one[0, 0]) for guess in fan[0])  # the plain guess is one of them
    speeds = torch.linalg.vector_norm(fan[0, :, 0] - observed[0, -1], dim=-1) / 5**0.5
    assert speeds.min() == pytest.approx(0.5) and speeds.max() == pytest.approx(1.5)
    with pytest.raises(ValueError, match=r"observed must be \(B, T_obs >= 2, 2\)"):
        constant_velocity(torch.zeros(1, 1, 2), 3)
