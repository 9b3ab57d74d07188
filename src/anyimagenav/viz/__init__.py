"""Pictures: error-distribution plots, BEV map renderings, episode videos, rerun logging.

Everything is drawn with numpy and OpenCV (no matplotlib); images are ``(H, W, 3)``
uint8 **RGB** arrays in the API and converted to BGR only when written to disk.
``import anyimagenav.viz`` loads no heavy package; cv2 is imported when drawing.
"""

from anyimagenav.viz.canvas import save_png
from anyimagenav.viz.plots import cdf_plot

__all__ = ["cdf_plot", "save_png"]
