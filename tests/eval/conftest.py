import pytest
import torch

from kcalib import CalibDNN, CalibDNNConfig
from kcalib.data import CalibrationDataset, SimulatorConfig, SyntheticFrames
from kcalib.eval import evaluate

SIZE = (48, 160)


@pytest.fixture(scope="module")
def report():
    frames = SyntheticFrames(
        2, seed=5, config=SimulatorConfig(image_size=SIZE, focal=93.0, beams=32, azimuth_step_deg=0.5)
    )
    frames = [frames[0], frames[1]]
    probe = CalibrationDataset(frames)
    dataset = CalibrationDataset(frames, SIZE, densify_kernel=3, perturbations=probe.fixed_perturbations(6, seed=0))
    torch.manual_seed(0)
    model = CalibDNN(CalibDNNConfig(image_size=SIZE, width=4, aggregation_pool=1, head_grid=(1, 2), densify_kernel=3))
    return evaluate(model, dataset, batch_size=4, progress=False)
