#version 450
// Projection scorer, forward-kinematics pass: one invocation per hypothesis turns its 40-d pose into
// the 3x4 skinning matrices of every joint and writes them as rows of the bone texture that
// scorer_skin.vert reads (texel 3 j + r of row h = row r of joint j's matrix of hypothesis h).
// The same tree walk as render.kinematics (float32 here): joints in index order, every parent first;
// a joint's local rotation is the product of its DOF slots' axis-angle rotations in table order
// (L = R(d0) R(d1) R(d2)); Rg_j = Rg_parent L, p_j = p_parent + Rg_parent offset_j, the root at
// the pose's translation; skinning matrix = [Rg_j | p_j - Rg_j rest_j].
layout(local_size_x = 64) in;

struct Joint {
    ivec4 dof;      // xyz: pose index of DOF slot 0..2 (-1 = unused); w: parent joint (-1 = root)
    vec4 axis[3];   // unit axis of each slot (xyz)
    vec4 offset;    // xyz: offset from the parent in the parent's rest frame, mm
    vec4 rest;      // xyz: rest position (root at the origin), mm
};
layout(std430, binding = 2) readonly buffer Rig { Joint joints[]; };     // N_JOINTS entries
layout(std430, binding = 3) readonly buffer Poses { float poses[]; };    // (n, STATE_DIM)
layout(binding = 3, rgba32f) uniform writeonly image2D bones_out;        // (3 N_JOINTS, chunk)

uniform int n_hyp;  // hypotheses in this chunk

mat3 axis_angle(vec3 a, float angle) {  // Rodrigues, as scenes.skeleton.axis_angle_matrices
    float c = cos(angle), s = sin(angle), C = 1.0 - c;
    // GLSL matrices are column-major: mat3(column 0, column 1, column 2)
    return mat3(c + a.x * a.x * C, a.y * a.x * C + a.z * s, a.z * a.x * C - a.y * s,
                a.x * a.y * C - a.z * s, c + a.y * a.y * C, a.z * a.y * C + a.x * s,
                a.x * a.z * C + a.y * s, a.y * a.z * C - a.x * s, c + a.z * a.z * C);
}

void main() {
    int h = int(gl_GlobalInvocationID.x);
    if (h >= n_hyp) return;
    int base = h * STATE_DIM;
    mat3 Rg[N_JOINTS];
    vec3 pg[N_JOINTS];
    for (int j = 0; j < N_JOINTS; ++j) {
        Joint J = joints[j];
        mat3 L = mat3(1.0);
        for (int k = 0; k < 3; ++k) {
            int d = J.dof[k];
            if (d >= 0) L = L * axis_angle(J.axis[k].xyz, poses[base + d]);
        }
        int p = J.dof.w;
        if (p < 0) {
            Rg[j] = L;
            pg[j] = vec3(poses[base], poses[base + 1], poses[base + 2]);
        } else {
            pg[j] = pg[p] + Rg[p] * J.offset.xyz;
            Rg[j] = Rg[p] * L;
        }
        vec3 t = pg[j] - Rg[j] * J.rest.xyz;
        for (int r = 0; r < 3; ++r)
            imageStore(bones_out, ivec2(3 * j + r, h), vec4(Rg[j][0][r], Rg[j][1][r], Rg[j][2][r], t[r]));
    }
}
