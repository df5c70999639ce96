"""Query augmentations: contrast, brightness, Gaussian blur, sharpening on RGB only.

Depth gets no brightness or contrast change (its values carry geometry); templates are
never augmented. Tensors are float 0..255, [B,3,H,W]; parameters are drawn per sample.
"""

from __future__ import annotations

import torch
import torchvision.transforms.v2.functional as TF


def augment_rgb(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Randomly changes contrast and brightness (0.7..1.3), blurs (p 0.3, sigma 0.5..1.5)
    or sharpens (p 0.3, factor 1..2) each image of the batch."""
    out = []
    for img in x:
        r = torch.rand(6, generator=gen).tolist()
        im = img / 255.0
        im = TF.adjust_contrast(im, 0.7 + 0.6 * r[0])
        im = TF.adjust_brightness(im, 0.7 + 0.6 * r[1])
        if r[2] < 0.3:
            im = TF.gaussian_blur(im, kernel_size=[5, 5], sigma=[0.5 + r[3]])
        elif r[2] > 0.7:
            im = TF.adjust_sharpness(im, 1.0 + r[4])
        out.append(im.clamp(0.0, 1.0) * 255.0)
    return torch.stack(out)
