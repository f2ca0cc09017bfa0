"""GLSL 3.30 shaders: Lambert lighting with an ambient term, no shadows, for meshes and point splats."""

MESH_VERTEX = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_view;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in vec4 in_color;
out vec3 v_normal;
out vec3 v_position;
out vec2 v_uv;
out vec4 v_color;
void main() {
    gl_Position = u_mvp * vec4(in_position, 1.0);
    v_normal = mat3(u_view) * in_normal;
    v_position = (u_view * vec4(in_position, 1.0)).xyz;
    v_uv = in_uv;
    v_color = in_color;
}
"""

# Scanned meshes often have inconsistent winding, so the normal is turned towards the viewer
# (two-sided lighting) instead of trusting gl_FrontFacing.
MESH_FRAGMENT = """
#version 330
uniform vec3 u_light_dir;      // eye space, unit, pointing towards the light
uniform float u_ambient;
uniform vec4 u_base_color;
uniform bool u_use_texture;
uniform sampler2D u_texture;
in vec3 v_normal;
in vec3 v_position;
in vec2 v_uv;
in vec4 v_color;
out vec4 f_color;
void main() {
    vec3 n = normalize(v_normal);
    if (dot(n, -v_position) < 0.0) n = -n;
    float diffuse = max(dot(n, u_light_dir), 0.0);
    vec4 albedo = u_base_color * v_color;
    if (u_use_texture) albedo *= texture(u_texture, v_uv);
    vec3 rgb = albedo.rgb * (u_ambient + (1.0 - u_ambient) * diffuse);
    f_color = vec4(clamp(rgb, 0.0, 1.0), 1.0);
}
"""

# Point clouds as round splats facing the camera. The size is in pixels: either fixed
# (u_pixel_size > 0) or the projection of a world-space radius, which needs w_clip
# (the eye depth for perspective, 1 for orthographic). A splat has one normal and one
# position, so it is lit once, in the vertex shader, and passes one flat colour on: the
# same colours as lighting each fragment, with less setup per point on llvmpipe.
POINT_VERTEX = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_view;
uniform vec3 u_light_dir;      // eye space, unit, pointing towards the light
uniform float u_ambient;
uniform bool u_has_normals;
uniform float u_radius;        // splat radius, normalised model units
uniform float u_radius_scale;  // P[1][1] * framebuffer height / 2
uniform float u_pixel_size;    // > 0: fixed diameter in framebuffer pixels
uniform float u_min_size;      // smallest diameter, framebuffer pixels (one image pixel)
in vec3 in_position;
in vec3 in_normal;
in vec4 in_color;
flat out vec3 v_color;
void main() {
    gl_Position = u_mvp * vec4(in_position, 1.0);
    gl_PointSize = u_pixel_size > 0.0 ? u_pixel_size : max(u_min_size, 2.0 * u_radius * u_radius_scale / gl_Position.w);
    float light = 1.0;
    if (u_has_normals) {
        vec3 n = normalize(mat3(u_view) * in_normal);
        vec3 position = (u_view * vec4(in_position, 1.0)).xyz;
        if (dot(n, -position) < 0.0) n = -n;
        light = u_ambient + (1.0 - u_ambient) * max(dot(n, u_light_dir), 0.0);
    }
    v_color = clamp(in_color.rgb * light, 0.0, 1.0);
}
"""

POINT_FRAGMENT = """
#version 330
flat in vec3 v_color;
out vec4 f_color;
void main() {
    vec2 d = gl_PointCoord * 2.0 - 1.0;
    if (dot(d, d) > 1.0) discard;
    f_color = vec4(v_color, 1.0);
}
"""

# Averages each u_factor x u_factor block of a supersampled image into one pixel (a full-screen
# triangle from gl_VertexID, no vertex buffer).
DOWNSAMPLE_VERTEX = """
#version 330
void main() {
    vec2 corner = vec2(gl_VertexID & 1, gl_VertexID >> 1);
    gl_Position = vec4(corner * 4.0 - 1.0, 0.0, 1.0);
}
"""

DOWNSAMPLE_FRAGMENT = """
#version 330
uniform sampler2D u_image;
uniform int u_factor;
out vec4 f_color;
void main() {
    ivec2 base = ivec2(gl_FragCoord.xy) * u_factor;
    vec4 sum = vec4(0.0);
    for (int y = 0; y < u_factor; ++y)
        for (int x = 0; x < u_factor; ++x)
            sum += texelFetch(u_image, base + ivec2(x, y), 0);
    f_color = sum / float(u_factor * u_factor);
}
"""

# The factor-2 case (4x MSAA's stand-in): one bilinear fetch at the shared corner of 2 x 2 texels
# averages them, 15x faster on llvmpipe than the loop of four texelFetch above.
DOWNSAMPLE_2X_FRAGMENT = """
#version 330
uniform sampler2D u_image;     // linear filtering, no mipmaps
out vec4 f_color;
void main() {
    f_color = texture(u_image, gl_FragCoord.xy * 2.0 / vec2(textureSize(u_image, 0)));
}
"""

# The splat shaders before the level-of-detail path (lit per fragment, three interpolated
# outputs), kept to compare renders and speed with (Renderer._legacy_splats).
LEGACY_POINT_VERTEX = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_view;
uniform float u_radius;        // splat radius, normalised model units
uniform float u_radius_scale;  // P[1][1] * viewport height / 2
uniform float u_pixel_size;    // > 0: fixed diameter in pixels
in vec3 in_position;
in vec3 in_normal;
in vec4 in_color;
out vec3 v_normal;
out vec3 v_position;
out vec4 v_color;
void main() {
    gl_Position = u_mvp * vec4(in_position, 1.0);
    gl_PointSize = u_pixel_size > 0.0 ? u_pixel_size : max(1.0, 2.0 * u_radius * u_radius_scale / gl_Position.w);
    v_normal = mat3(u_view) * in_normal;
    v_position = (u_view * vec4(in_position, 1.0)).xyz;
    v_color = in_color;
}
"""

LEGACY_POINT_FRAGMENT = """
#version 330
uniform vec3 u_light_dir;
uniform float u_ambient;
uniform bool u_has_normals;
in vec3 v_normal;
in vec3 v_position;
in vec4 v_color;
out vec4 f_color;
void main() {
    vec2 d = gl_PointCoord * 2.0 - 1.0;
    if (dot(d, d) > 1.0) discard;
    float light = 1.0;
    if (u_has_normals) {
        vec3 n = normalize(v_normal);
        if (dot(n, -v_position) < 0.0) n = -n;
        light = u_ambient + (1.0 - u_ambient) * max(dot(n, u_light_dir), 0.0);
    }
    f_color = vec4(clamp(v_color.rgb * light, 0.0, 1.0), 1.0);
}
"""
