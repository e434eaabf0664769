/* Forward kinematics of the 11-cone body model, one work-item per pose.
 *
 * poses:  (N, SC_POSE_STRIDE) float: root x y z (mm), then (cos, sin) of the 24
 *         signed joint angles (dof 3 .. 26 of the pose vector), see common.h.
 * body:   SC_BODY_STRIDE floats (lengths mm, sphere radii mm).
 *         With SC_GROUPS (poses of several people in one launch; the host defines it
 *         only for such a fitness, so that the others compile to the same code as
 *         before): (G, SC_BODY_STRIDE), one body per group, and one more argument,
 *         group: (N,) int, the group of each pose.
 * points: (N, 22, 4) float: cone end points, world mm, w = sphere radius (mm);
 *         sphere 2k is the proximal end of part k, 2k + 1 the distal one.
 * Mirrors swarmcap.kinematics.forward_kinematics: a part's rotation is
 * R_parent @ R_axis1 @ R_axis2 ...; the chain is fixed by pose_layout.toml.
 */
#include "common.h"

typedef struct { float3 c0, c1, c2; } sc_rot;   /* columns of a 3x3 rotation */

#define TRIG_C(i) p[3 + 2 * ((i) - 3)]
#define TRIG_S(i) p[4 + 2 * ((i) - 3)]

/* R @ Rx(a), R @ Ry(a), R @ Rz(a) with c = cos a, s = sin a. */
SC_INLINE sc_rot sc_rx(sc_rot R, float c, float s) {
    sc_rot o; o.c0 = R.c0; o.c1 = R.c1 * c + R.c2 * s; o.c2 = R.c2 * c - R.c1 * s; return o;
}
SC_INLINE sc_rot sc_ry(sc_rot R, float c, float s) {
    sc_rot o; o.c0 = R.c0 * c - R.c2 * s; o.c1 = R.c1; o.c2 = R.c0 * s + R.c2 * c; return o;
}
SC_INLINE sc_rot sc_rz(sc_rot R, float c, float s) {
    sc_rot o; o.c0 = R.c0 * c + R.c1 * s; o.c1 = R.c1 * c - R.c0 * s; o.c2 = R.c2; return o;
}
SC_INLINE float3 sc_off(sc_rot R, float x, float y, float z) {
    return R.c0 * x + R.c1 * y + R.c2 * z;
}
SC_INLINE void sc_put(__global float *out, int k, float3 x, float r) {
    out[4 * k + 0] = x.x; out[4 * k + 1] = x.y; out[4 * k + 2] = x.z; out[4 * k + 3] = r;
}
/* Distal end pulled in along the axis by the distal radius (head, torso). */
SC_INLINE float3 sc_capped(float3 a, float3 b, float r) {
    float3 d = b - a;
    float len = SC_SQRTF(d.x * d.x + d.y * d.y + d.z * d.z);
    float inv = 1.0f / SC_MAX(len, 1e-9f);
    return b - d * (inv * r);
}

#ifdef SC_GROUPS
#define SC_KIN_GROUP_PARAMS , __global const int *group
#else
#define SC_KIN_GROUP_PARAMS
#endif

__kernel void kinematics(__global const float *poses, __constant float *body,
                         __global float *points, const int n SC_KIN_GROUP_PARAMS)
{
    const int i = get_global_id(0);
    if (i >= n) return;
#ifdef SC_GROUPS
    body += (size_t)group[i] * SC_BODY_STRIDE;
#endif
    __global const float *p = poses + (size_t)i * SC_POSE_STRIDE;
    __global float *out = points + (size_t)i * SC_SPHERES * 4;
    __constant float *L = body + SC_BODY_LENGTHS;
    __constant float *rad = body + SC_BODY_RADII;
    const float Lp = L[0], Lt = L[1], Lh = L[2], hw = L[3], sw = L[4], sd = L[5];
    const float Lua = L[6], Lfa = L[7], Lth = L[8], Lsh = L[9];

    sc_rot I;
    I.c0 = (float3)(1.0f, 0.0f, 0.0f); I.c1 = (float3)(0.0f, 1.0f, 0.0f); I.c2 = (float3)(0.0f, 0.0f, 1.0f);
    /* root: yaw (z), pitch (x), roll (y) */
    sc_rot Rr = sc_ry(sc_rx(sc_rz(I, TRIG_C(3), TRIG_S(3)), TRIG_C(4), TRIG_S(4)), TRIG_C(5), TRIG_S(5));
    const float3 root = (float3)(p[0], p[1], p[2]);
    const float3 waist = root + sc_off(Rr, 0.0f, 0.0f, Lp);
    const float3 hip_l = root + sc_off(Rr, -hw, 0.0f, 0.0f);
    const float3 hip_r = root + sc_off(Rr, hw, 0.0f, 0.0f);
    /* torso: flex (x), lateral (y), twist (z) */
    sc_rot Rt = sc_rz(sc_ry(sc_rx(Rr, TRIG_C(6), TRIG_S(6)), TRIG_C(7), TRIG_S(7)), TRIG_C(8), TRIG_S(8));
    const float3 neck = waist + sc_off(Rt, 0.0f, 0.0f, Lt);
    /* head: flex (x), twist (z) */
    sc_rot Rh = sc_rz(sc_rx(Rt, TRIG_C(9), TRIG_S(9)), TRIG_C(10), TRIG_S(10));
    const float3 head_top = neck + sc_off(Rh, 0.0f, 0.0f, Lh);

    /* left arm: dofs 11-14, right arm 15-18; left leg 19-22, right leg 23-26 */
    const float3 sh_l = neck + sc_off(Rt, -sw, 0.0f, -sd);
    sc_rot Rul = sc_rz(sc_ry(sc_rx(Rt, TRIG_C(11), TRIG_S(11)), TRIG_C(12), TRIG_S(12)), TRIG_C(13), TRIG_S(13));
    const float3 el_l = sh_l + sc_off(Rul, 0.0f, 0.0f, -Lua);
    sc_rot Rfl = sc_rx(Rul, TRIG_C(14), TRIG_S(14));
    const float3 wr_l = el_l + sc_off(Rfl, 0.0f, 0.0f, -Lfa);

    const float3 sh_r = neck + sc_off(Rt, sw, 0.0f, -sd);
    sc_rot Rur = sc_rz(sc_ry(sc_rx(Rt, TRIG_C(15), TRIG_S(15)), TRIG_C(16), TRIG_S(16)), TRIG_C(17), TRIG_S(17));
    const float3 el_r = sh_r + sc_off(Rur, 0.0f, 0.0f, -Lua);
    sc_rot Rfr = sc_rx(Rur, TRIG_C(18), TRIG_S(18));
    const float3 wr_r = el_r + sc_off(Rfr, 0.0f, 0.0f, -Lfa);

    sc_rot Rtl = sc_rz(sc_ry(sc_rx(Rr, TRIG_C(19), TRIG_S(19)), TRIG_C(20), TRIG_S(20)), TRIG_C(21), TRIG_S(21));
    const float3 kn_l = hip_l + sc_off(Rtl, 0.0f, 0.0f, -Lth);
    sc_rot Rsl = sc_rx(Rtl, TRIG_C(22), TRIG_S(22));
    const float3 an_l = kn_l + sc_off(Rsl, 0.0f, 0.0f, -Lsh);

    sc_rot Rtr = sc_rz(sc_ry(sc_rx(Rr, TRIG_C(23), TRIG_S(23)), TRIG_C(24), TRIG_S(24)), TRIG_C(25), TRIG_S(25));
    const float3 kn_r = hip_r + sc_off(Rtr, 0.0f, 0.0f, -Lth);
    sc_rot Rsr = sc_rx(Rtr, TRIG_C(26), TRIG_S(26));
    const float3 an_r = kn_r + sc_off(Rsr, 0.0f, 0.0f, -Lsh);

    /* parts: pelvis torso head upper_arm_l upper_arm_r forearm_l forearm_r
     *        thigh_l thigh_r shin_l shin_r */
    sc_put(out, 0, root, rad[0]);      sc_put(out, 1, waist, rad[1]);
    sc_put(out, 2, waist, rad[2]);     sc_put(out, 3, sc_capped(waist, neck, rad[3]), rad[3]);
    sc_put(out, 4, neck, rad[4]);      sc_put(out, 5, sc_capped(neck, head_top, rad[5]), rad[5]);
    sc_put(out, 6, sh_l, rad[6]);      sc_put(out, 7, el_l, rad[7]);
    sc_put(out, 8, sh_r, rad[8]);      sc_put(out, 9, el_r, rad[9]);
    sc_put(out, 10, el_l, rad[10]);    sc_put(out, 11, wr_l, rad[11]);
    sc_put(out, 12, el_r, rad[12]);    sc_put(out, 13, wr_r, rad[13]);
    sc_put(out, 14, hip_l, rad[14]);   sc_put(out, 15, kn_l, rad[15]);
    sc_put(out, 16, hip_r, rad[16]);   sc_put(out, 17, kn_r, rad[17]);
    sc_put(out, 18, kn_l, rad[18]);    sc_put(out, 19, an_l, rad[19]);
    sc_put(out, 20, kn_r, rad[20]);    sc_put(out, 21, an_r, rad[21]);
}
