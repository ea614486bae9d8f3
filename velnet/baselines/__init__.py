"""Baselines that are not the CNN: classical blur estimation from one image, two-frame optical flow."""

MIN_IMAGE_PX = 16  # the blur and flow baselines need a few windows of texture


def check_image_size(width_px: int, height_px: int, what: str) -> None:
    """ValueError when an image is too small for a baseline (`what` names it in the message)."""
    if min(width_px, height_px) < MIN_IMAGE_PX:
        raise ValueError(f"image {width_px}x{height_px} is too small for {what} "
                         f"(at least {MIN_IMAGE_PX}x{MIN_IMAGE_PX})")
