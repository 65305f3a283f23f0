"""Drawing into an offscreen buffer and reading the pixels back (tests, demo, command line)."""

import bpy
import numpy as np


def enable_gpu(scene):
    """In background mode the GPU starts with the first render: make a tiny Workbench one."""
    if not bpy.app.background:
        return
    render = scene.render
    saved = render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage
    made_camera = scene.camera is None
    if made_camera:  # a render needs a camera
        scene.camera = bpy.data.objects.new("closest_surface_camera", bpy.data.cameras.new("closest_surface_camera"))
    try:
        render.engine = 'BLENDER_WORKBENCH'
        render.resolution_x = render.resolution_y = 4
        render.resolution_percentage = 100
        bpy.ops.render.render()
    finally:
        render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage = saved
        if made_camera:
            camera = scene.camera
            scene.camera = None
            data = camera.data
            bpy.data.objects.remove(camera)
            bpy.data.cameras.remove(data)


def draw_pixels(width, height, view, projection, draw, background=(0.0, 0.0, 0.0, 0.0)):
    """Call ``draw()`` with the given matrices into a ``width`` x ``height`` buffer.

    Returns
    -------
    ndarray, shape (height, width, 4), float32
        RGBA, row 0 at the bottom.
    """
    import gpu

    offscreen = gpu.types.GPUOffScreen(width, height)
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=background, depth=1.0)
            with gpu.matrix.push_pop():
                gpu.matrix.load_matrix(view)
                gpu.matrix.load_projection_matrix(projection)
                draw()
            buffer = framebuffer.read_color(0, 0, width, height, 4, 0, 'FLOAT')
    finally:
        offscreen.free()
    buffer.dimensions = width * height * 4
    return np.array(buffer, dtype=np.float32).reshape(height, width, 4)


def pixel_projection(width, height):
    """Projection for drawing in pixel coordinates from the bottom left."""
    from mathutils import Matrix

    projection = Matrix.Identity(4)
    projection[0][0], projection[1][1] = 2.0 / width, 2.0 / height
    projection[0][3] = projection[1][3] = -1.0
    return projection
