#version 330
// Linear-blend skinning + per-camera projection of one body, instanced over (frame, camera) tiles.
// Instance i draws tile (first_tile + i) of the batch: frame = tile / n_cams, camera = tile % n_cams,
// placed at atlas cell i (row-major, atlas_cols cells per row, each tile_size pixels).

uniform sampler2D bones;   // RGBA32F, (3*J) x n_frames: row r of skinning matrix S_j at texel (3j + r, frame)
uniform sampler2D cams;    // RGBA32F, 4 x n_cams: row r of (GL projection @ view) at texel (r, camera)
uniform int n_cams;
uniform int first_tile;    // global index of the tile drawn by instance 0
uniform int first_frame;   // frame held by row 0 of `bones`
uniform ivec2 tile_size;   // camera image width, height, px
uniform ivec2 atlas_size;  // framebuffer width, height, px
uniform int atlas_cols;

in vec3 in_pos;            // rest-pose vertex, mm
in ivec4 in_bone;
in vec4 in_weight;

out float v_zcam;          // camera z, mm
flat out int v_cell;

vec4 bone_row(int j, int r, int frame) {
    return texelFetch(bones, ivec2(3 * j + r, frame), 0);
}

void main() {
    int tile = first_tile + gl_InstanceID;
    int frame = tile / n_cams - first_frame;
    int cam = tile - (tile / n_cams) * n_cams;
    vec4 p = vec4(in_pos, 1.0);
    vec3 w = vec3(0.0);
    for (int k = 0; k < 4; ++k) {
        if (in_weight[k] == 0.0) continue;
        w += in_weight[k] * vec3(dot(bone_row(in_bone[k], 0, frame), p),
                                 dot(bone_row(in_bone[k], 1, frame), p),
                                 dot(bone_row(in_bone[k], 2, frame), p));
    }
    vec4 q = vec4(w, 1.0);
    vec4 clip = vec4(dot(texelFetch(cams, ivec2(0, cam), 0), q), dot(texelFetch(cams, ivec2(1, cam), 0), q),
                     dot(texelFetch(cams, ivec2(2, cam), 0), q), dot(texelFetch(cams, ivec2(3, cam), 0), q));
    // move the camera's NDC square [-1, 1]^2 onto its atlas cell (exact pixel offsets)
    int cx = gl_InstanceID % atlas_cols;
    int cy = gl_InstanceID / atlas_cols;
    vec2 scale = vec2(tile_size) / vec2(atlas_size);
    vec2 shift = (2.0 * vec2(cx, cy) * vec2(tile_size) + vec2(tile_size)) / vec2(atlas_size) - 1.0;
    gl_Position = vec4(clip.xy * scale + clip.w * shift, clip.z, clip.w);
    v_zcam = clip.w;
    v_cell = gl_InstanceID;
}
