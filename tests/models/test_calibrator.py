import torch

from kcalib import CalibDNN, CalibDNNConfig, Cascade
from kcalib.models.calibrator import Calibrator
from kcalib.refine import PerFrameRefinement


def test_every_estimator_is_a_calibrator_and_other_objects_are_not():
    model = CalibDNN(CalibDNNConfig(image_size=(32, 96), width=4))
    for calibrator in (model, Cascade([model]), PerFrameRefinement(model)):
        assert isinstance(calibrator, Calibrator), type(calibrator).__name__

    class NoCalibrate:
        def forward(self, x):
            return x

    assert not isinstance(NoCalibrate(), Calibrator) and not isinstance(torch.eye(4), Calibrator)
