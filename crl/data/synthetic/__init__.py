"""The synthetic stereo generator: random layered scenes with exact disparity and occlusion.

    dataset.py   SyntheticStereo, the `synthetic` dataset (crl.data.make_dataset)
    options.py   SceneOptions, the scene knobs: their checks and command-line flags
    scene.py     a scene's layers: background, ground plane, objects, bars
    render.py    both views and both disparity maps from the layers
    shading.py   the one light that shades curved objects
    textures.py  surface textures
    write.py     `python -m crl.data.synthetic.write`: scenes to disk in the FlyingThings3D layout
"""

from crl.data.synthetic.dataset import SyntheticStereo, quantise, to_uint8
from crl.data.synthetic.options import SceneOptions

__all__ = ["SceneOptions", "SyntheticStereo", "quantise", "to_uint8"]
