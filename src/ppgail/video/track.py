"""Former home of tracking, cleaning and overlay; kept as an import path for old callers.

The code lives in :mod:`ppgail.video.deepsort` (DeepSORT adapter), :mod:`ppgail.video.clean`
(cleaning) and :mod:`ppgail.video.overlay` (QA video). New code imports from those.
"""

from ppgail.video.clean import clean_tracks, link_fragments, read_corrections
from ppgail.video.deepsort import PREDATOR_ID, TrackError, shape_embedding, track_recording
from ppgail.video.overlay import overlay_video

__all__ = ["PREDATOR_ID", "TrackError", "clean_tracks", "link_fragments", "overlay_video",
           "read_corrections", "shape_embedding", "track_recording"]
