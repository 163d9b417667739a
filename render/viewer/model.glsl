// MODEL.md version 2 in GLSL ES 3.00: the key blend and one edit's push (shadingrig's fifth implementation).
// model.glsl: the tables, the parameters struct and the push; blend.glsl: the key blend. Shared by the blend
// pass (blend.frag) and the shading pass (shade.frag). Every table of the rig is one
// RGBA32F texture, uData, read with texelFetch (no filtering, exact float32), 2048 texels a row:
//   edit e  (4 texels at uEditBase + 4e): [pivot.xyz, projection] [keyStart, keyCount, triStart, triCount]
//                                          [centre.xyz, segStart] [segCount, 0, 0, 0]
//   key k   (5 texels at uKeyBase + 5k):  [light.xyz, frame] [position.xyz, gain]
//                                          [size, rotation (deg), bend, bulge] [anisotropy, sharpness, radius, k_n]
//                                          [X_k.xyz (the key's point of the linear blend), 0]
//   triangle t (4 texels at uTriBase + 4t): [k_i, k_j, k_k, 0] [inverse row-major 0..3] [4..7] [8, 0, 0, 0]
//   segment s  (1 texel at uSegBase + s): [k_a, k_b, 0, 0]
// Key, triangle and segment indices are global (the edit's first key added), as in the OSL exporter.
precision highp float;
precision highp int;
precision highp sampler2D;

uniform sampler2D uData;
uniform int uEditBase;
uniform int uKeyBase;
uniform int uTriBase;
uniform int uSegBase;
uniform int uNumEdits;
uniform int uDrive;        // 0 light, 1 frame
uniform int uInterp;       // 0 linear (version 2), 1 spherical-gaussian (version 1)
uniform float uKappa;      // the spherical-Gaussian sharpness
uniform vec3 uLight;       // unit, towards the light, rig space
uniform float uFrame;      // frame-driven rigs
uniform vec3 uUp;          // the rig's up axis a
uniform vec3 uFwd;         // its fallback where |a . z| > 0.999

#define K_W 10.0
#define TINY 1e-20
#define AXIS_EPS2 1e-12
#define PI 3.14159265358979
#define HALF_PI 1.5707963267949

vec4 tx(int t) { return texelFetch(uData, ivec2(t & 2047, t >> 11), 0); }

// one edit's parameters at the current light (or frame): MODEL.md "Edits under changing light"
struct EditP {
    vec3 pe; float G;        // locator, gain
    float sigma; float rot; float bend; float bulge;
    float alpha; float s; float rho; float kn;
    vec3 po; float proj;     // pivot, projection (0 pivot, 1 light)
};

vec3 safeNormalize(vec3 v) { float q = dot(v, v); return q > TINY ? v / sqrt(q) : vec3(0.0); }

float smoothstep01(float x) { float c = clamp(x, 0.0, 1.0); return c * c * (3.0 - 2.0 * c); }

// What of one edit does not change over the surface (MODEL.md "One edit", step 1 and the constants of 3-6):
// the frame (x, y, z), 1 / (pi sigma), cos and sin of the rotation, lambda and the exponent (2 - s) / 2.
// The blend pass stores it per edit (7 texels); the shading pass reads it at every pixel.
struct EditF {
    vec3 pe; float G;
    vec3 z; float invPiSigma;
    vec3 x; float cr;
    vec3 y; float sr;
    vec3 po; float kn;
    float bulge; float bend; float lam; float vexp;
    float rho;
};

EditF prepare(EditP P, vec3 L) {
    // 1. frame: z towards the locator from the pivot (or the light, projection "light")
    vec3 z = P.proj > 0.5 ? L : safeNormalize(P.pe - P.po);
    vec3 a = abs(dot(uUp, z)) > 0.999 ? uFwd : uUp;
    vec3 x = safeNormalize(cross(a, z));
    float ar = radians(P.rot);
    return EditF(P.pe, P.G, z, 1.0 / (PI * P.sigma), x, cos(ar), cross(z, x), sin(ar), P.po, P.kn,
                 P.bulge, P.bend, 1.0 - P.alpha, (2.0 - P.s) / 2.0, P.rho);
}

// MODEL.md "One edit", steps 2-9: the push B at point p with unit normal n. The factors that are often 0
// (the falloff beyond rho, the normal weight facing away) come first, so that most pixels stop early.
float editPush(EditF F, vec3 p, vec3 n) {
    vec3 dv = F.pe - p;
    float dd = dot(dv, dv);
    if (dd <= TINY) return 0.0;
    float dist = sqrt(dd);
    vec3 d = dv / dist;
    // 7. distance falloff
    float omega = smoothstep01((F.rho - dist) / (F.rho / 4.0));
    if (omega <= 0.0) return 0.0;
    // 8. normal weight: n' towards the pivot sphere's normal by k_n
    vec3 sv = p - F.po;
    float ss = dot(sv, sv);
    vec3 mixn = ss > TINY ? (1.0 - F.kn) * n + F.kn * (sv / sqrt(ss)) : n;
    float mm = dot(mixn, mixn);
    float gamma = mm > TINY ? dot(mixn / sqrt(mm), d) : 0.0;
    if (gamma <= 0.0) return 0.0;
    // 2. direction to the locator in the edit's frame
    float dx = dot(d, F.x), dy = dot(d, F.y), dz = dot(d, F.z);
    float r2 = dx * dx + dy * dy;
    bool nearAxis = r2 < AXIS_EPS2;
    if (nearAxis && dz < 0.0) return 0.0;  // the antipode
    float r = nearAxis ? 1.0 : sqrt(r2);
    float ratio = nearAxis ? 1.0 + r2 / 6.0 : atan(r, dz) / r;
    // 3. lit-sphere coordinates, 4. rotation
    float qx = ratio * F.invPiSigma * dx, qy = ratio * F.invPiSigma * dy;
    float q1 = F.cr * qx - F.sr * qy, q2 = F.sr * qx + F.cr * qy;
    // 5. warp, w = (bulge, bend); the hemisphere mask |t| < pi/2
    float t = K_W * (F.bulge * q1 + F.bend * q2);
    if (abs(t) >= HALF_PI) return 0.0;
    float ct = cos(t), st = sin(t);
    float uw = ct * (q1 - F.bulge) - st * (q2 - F.bend) + F.bulge;
    float vw = st * (q1 - F.bulge) + ct * (q2 - F.bend) + F.bend;
    // 6. shape
    float I = exp(-F.lam * uw * uw - pow(vw * vw + TINY, F.vexp) / F.lam);
    // 9. push
    return F.G * omega * gamma * I;
}
