// MODEL.md "Edits under changing light": one edit's parameters at the light (or frame), from the tables.
// Needs model.glsl before it.
void addKey(inout EditP P, int k, float w) {
    vec4 b = tx(uKeyBase + 5 * k + 1), c = tx(uKeyBase + 5 * k + 2), d = tx(uKeyBase + 5 * k + 3);
    P.G += w * b.w;
    P.sigma += w * c.x; P.rot += w * c.y; P.bend += w * c.z; P.bulge += w * c.w;
    P.alpha += w * d.x; P.s += w * d.y; P.rho += w * d.z; P.kn += w * d.w;
}

vec3 keyPos(int k) { return tx(uKeyBase + 5 * k + 1).xyz; }

// locators about the pivot, distance and direction apart (version 2); Cartesian where the directions cancel
void polar(inout vec3 su, inout float sr, inout vec3 pc, vec3 po, int k, float w) {
    vec3 pk = keyPos(k);
    float rk = length(pk - po);
    su += w * (pk - po) / max(rk, TINY);
    sr += w * rk;
    pc += w * pk;
}

EditP blendEdit(int e) {
    vec4 e0 = tx(uEditBase + 4 * e), e1 = tx(uEditBase + 4 * e + 1);
    vec4 e2 = tx(uEditBase + 4 * e + 2), e3 = tx(uEditBase + 4 * e + 3);
    EditP P = EditP(vec3(0.0), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, e0.xyz, e0.w);
    int k0 = int(e1.x), nk = int(e1.y);
    if (nk == 1) {
        addKey(P, k0, 1.0);
        P.pe = keyPos(k0);
        return P;
    }
    if (uDrive == 1) {
        // linear in frame between neighbouring keys (stored by frame), held outside the keyed range
        int ka = k0, kb = k0;
        float t = 0.0;
        float first = tx(uKeyBase + 5 * k0).w, last = tx(uKeyBase + 5 * (k0 + nk - 1)).w;
        if (uFrame <= first) {
            ka = k0; kb = k0;
        } else if (uFrame >= last) {
            ka = k0 + nk - 1; kb = ka;
        } else {
            for (int k = k0; k < k0 + nk - 1; ++k) {
                float fa = tx(uKeyBase + 5 * k).w, fb = tx(uKeyBase + 5 * (k + 1)).w;
                if (fa <= uFrame && uFrame < fb) { ka = k; kb = k + 1; t = (uFrame - fa) / (fb - fa); }
            }
        }
        addKey(P, ka, 1.0 - t);
        addKey(P, kb, t);
        P.pe = (1.0 - t) * keyPos(ka) + t * keyPos(kb);
        return P;
    }
    if (uInterp == 1) {
        // version 1: w_k = exp(kappa (L . L_k - 1)) normalised, the largest exponent subtracted first
        float xmax = -1e30;
        for (int k = k0; k < k0 + nk; ++k) xmax = max(xmax, uKappa * (dot(uLight, tx(uKeyBase + 5 * k).xyz) - 1.0));
        float wsum = 0.0;
        for (int k = k0; k < k0 + nk; ++k) wsum += exp(uKappa * (dot(uLight, tx(uKeyBase + 5 * k).xyz) - 1.0) - xmax);
        for (int k = k0; k < k0 + nk; ++k) {
            float w = exp(uKappa * (dot(uLight, tx(uKeyBase + 5 * k).xyz) - 1.0) - xmax) / wsum;
            addKey(P, k, w);
            P.pe += w * keyPos(k);
        }
        return P;
    }
    // version 2 "linear": x(L), the azimuthal equidistant point about c on the plane x . c = 1
    vec3 c = e2.xyz;
    float dc = dot(uLight, c);
    vec3 tg = uLight - dc * c;
    float sl = length(tg);
    vec3 x = c + (atan(sl, dc) / max(sl, 1e-12)) * tg;
    ivec3 kk = ivec3(k0);
    vec3 w = vec3(0.0);
    bool found = false;
    int t0 = int(e1.z), nt = int(e1.w);
    for (int t = t0; t < t0 + nt; ++t) {
        if (found) break;
        vec4 a = tx(uTriBase + 4 * t), m0 = tx(uTriBase + 4 * t + 1), m1 = tx(uTriBase + 4 * t + 2), m2 = tx(uTriBase + 4 * t + 3);
        vec3 b = vec3(dot(m0.xyz, x), m0.w * x.x + m1.x * x.y + m1.y * x.z, m1.z * x.x + m1.w * x.y + m2.x * x.z);
        if (b.x >= -1e-9 && b.y >= -1e-9 && b.z >= -1e-9) {
            b = max(b, vec3(0.0));
            w = b / (b.x + b.y + b.z);
            kk = ivec3(a.xyz);
            found = true;
        }
    }
    if (!found) {
        // the nearest point of the boundary segments, the first of equally near ones
        float best = 1e30;
        int s0 = int(e2.w), ns = int(e3.x);
        for (int sg = s0; sg < s0 + ns; ++sg) {
            vec4 ab = tx(uSegBase + sg);
            int ia = int(ab.x), ib = int(ab.y);
            vec3 pa = tx(uKeyBase + 5 * ia + 4).xyz;
            vec3 d = tx(uKeyBase + 5 * ib + 4).xyz - pa;
            float tt = clamp(dot(x - pa, d) / dot(d, d), 0.0, 1.0);
            vec3 off = x - (pa + tt * d);
            float dist = dot(off, off);
            if (dist < best) { best = dist; kk = ivec3(ia, ib, ia); w = vec3(1.0 - tt, tt, 0.0); }
        }
    }
    vec3 su = vec3(0.0), pc = vec3(0.0);
    float sr = 0.0;
    for (int i = 0; i < 3; ++i) {
        if (w[i] != 0.0) {
            addKey(P, kk[i], w[i]);
            polar(su, sr, pc, P.po, kk[i], w[i]);
        }
    }
    float nu = length(su);
    P.pe = nu <= 1e-6 ? pc : P.po + sr * su / nu;
    return P;
}

