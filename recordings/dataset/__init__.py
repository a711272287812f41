"""The dataset format (docs/recordings.md, "Datasets"): one package owns reading, validating and
writing it.

A dataset is a session without video: detections and ground truth. A folder holds `dataset.toml`
(units, frame numbers, cameras with their image sizes, the scene file's name), `people.csv` (per
annotated frame, each person's id and ground-truth floor position) and `boxes.csv` (per frame,
person and camera, the box xmin, ymin, xmax, ymax in pixels), and usually `scene.toml`.
`calibrate dataset wildtrack` writes one from WILDTRACK; a lab with its own annotated session
writes the same files (`write_dataset`), and `calibrate noise` / `clusterhead score` read them.

Modules: `model` (`Dataset`, `DatasetCamera`, `DatasetError`, `check_dataset`, the file names),
`reader` (`load_dataset`, `describe`), `writer` (`write_dataset`).
"""

from recordings.dataset.model import (BOXES_FILE, DATASET_FILE, FORMAT_VERSION, PEOPLE_FILE, Dataset, DatasetCamera,
                                      DatasetError, check_dataset)
from recordings.dataset.reader import describe, load_dataset
from recordings.dataset.writer import write_dataset

__all__ = ["BOXES_FILE", "DATASET_FILE", "FORMAT_VERSION", "PEOPLE_FILE", "Dataset", "DatasetCamera", "DatasetError",
           "check_dataset", "describe", "load_dataset", "write_dataset"]
