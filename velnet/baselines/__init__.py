"""Baselines that are not the CNN: classical blur estimation from one image, two-frame optical flow."""

MIN_IMAGE_PX = 16  # the blur and flow baselines need a few windows of texture


def check_image_size(width_px: int, height_px: int, what: str) -> None:
    """ValueError when an image is too small for a baseline (`what` names it in the message)."""
    if min(width_px, height_px) < MIN_IMAGE_PX:
        raise ValueError(f"image {width_px}x{height_px} is too small for {what} "
                         f"(at least {MIN_IMAGE_PX}x{MIN_IMAGE_PX})")


def working_size(image, camera, max_side_px: int | None = None):
    """(image, camera) resized so the long side is at most max_side_px (BASELINE_MAX_SIDE_PX); focal length scales.

    The classical baselines cost grows with the pixel count (a 4000x3000 photo took over 300 s); blur and
    flow in pixels shrink with the image, and the scaled camera keeps the metric speed the same.
    """
    import numpy as np
    from PIL import Image

    from data_tools.limits import BASELINE_MAX_SIDE_PX

    h, w = image.shape[:2]
    scale = (max_side_px or BASELINE_MAX_SIDE_PX) / max(h, w)
    if scale >= 1:
        return image, camera
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = np.stack([np.asarray(Image.fromarray(image[..., c].astype(np.float32), mode="F").resize(size, Image.BOX))
                      for c in range(image.shape[2])], axis=-1)
    return small.astype(image.dtype), camera.at_size(*size)
