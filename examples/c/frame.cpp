// frame: what a C++ driving stack does with strajnet each cycle. It builds a frame in code
// (the ego and three other agents with 11-step histories, a few map polylines, a traffic
// light, in a UTM-sized world frame), runs the model on it and prints the predicted occupancy
// and flow at a few world points.
//
//   frame [--backend cpu|gpu|auto] [--seed S]
//
// The deterministic weights (seed 1) are not a trained model: the numbers show the plumbing,
// not a forecast. The program checks what must hold whatever the weights: probabilities in
// [0, 1], exactly 0 far outside the grid, world -> cell -> world within a micrometre, and
// that a malformed frame is refused with the offending field named.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "strajnet.h"

namespace {

// A failed call as an exception carrying the library's message.
void check(StrajnetStatus status, const char *what) {
    if (status != STRAJNET_OK)
        throw std::runtime_error(std::string(what) + ": " + strajnet_last_error() + " [" +
                                 strajnet_status_name(status) + "]");
}

// The handles as RAII owners: each is freed once, by its own function.
struct FreeModel { void operator()(StrajnetModel *m) const { strajnet_model_free(m); } };
struct FreeSession { void operator()(StrajnetSession *s) const { strajnet_session_free(s); } };
struct FreeGeoref { void operator()(StrajnetGeoref *g) const { strajnet_georef_free(g); } };
using Model = std::unique_ptr<StrajnetModel, FreeModel>;
using Session = std::unique_ptr<StrajnetSession, FreeSession>;
using Georef = std::unique_ptr<StrajnetGeoref, FreeGeoref>;

constexpr size_t H = STRAJNET_HISTORY;

// The agents of the frame as a stack keeps them: one array per field, agent-major.
struct Agents {
    std::vector<int32_t> type;
    std::vector<int64_t> id;
    std::vector<double> x, y;
    std::vector<float> heading, length, width, vx, vy;
    std::vector<uint8_t> valid;

    // An agent driving straight at `speed` along `heading`, at (x0, y0) now, seen for the last
    // `seen` steps.
    void add(int32_t kind, int64_t track, double x0, double y0, float heading_rad, float speed, float len,
             float wid, size_t seen) {
        type.push_back(kind);
        id.push_back(track);
        for (size_t s = 0; s < H; s++) {
            double back = 0.1 * double(H - 1 - s) * speed;  // metres travelled since step s
            x.push_back(x0 - back * std::cos(heading_rad));
            y.push_back(y0 - back * std::sin(heading_rad));
            heading.push_back(heading_rad);
            length.push_back(len);
            width.push_back(wid);
            vx.push_back(speed * std::cos(heading_rad));
            vy.push_back(speed * std::sin(heading_rad));
            valid.push_back(s + seen >= H ? 1 : 0);
        }
    }
};

struct Map {
    std::vector<double> x, y;
    std::vector<int32_t> type;
    std::vector<int64_t> id;

    void polyline(int64_t line, int32_t kind, double x0, double y0, double dx, double dy, int points) {
        for (int i = 0; i < points; i++) {
            x.push_back(x0 + i * dx);
            y.push_back(y0 + i * dy);
            type.push_back(kind);
            id.push_back(line);
        }
    }
};

// The C view of the stack's arrays (they must outlive every call that reads the frame).
StrajnetFrame view(const Agents &a, const Map &m, const std::vector<double> &light_x, const std::vector<double> &light_y,
                   const std::vector<int32_t> &light_state) {
    StrajnetFrame f;
    std::memset(&f, 0, sizeof f);
    f.scenario_id = "frame.cpp";
    f.agents.count = a.type.size();
    f.agents.object_type = a.type.data();
    f.agents.id = a.id.data();
    f.agents.x = a.x.data();
    f.agents.y = a.y.data();
    f.agents.heading = a.heading.data();
    f.agents.length = a.length.data();
    f.agents.width = a.width.data();
    f.agents.vx = a.vx.data();
    f.agents.vy = a.vy.data();
    f.agents.valid = a.valid.data();
    f.ego = 0;
    f.map.count = m.type.size();
    f.map.x = m.x.data();
    f.map.y = m.y.data();
    f.map.road_type = m.type.data();
    f.map.polyline_id = m.id.data();
    f.lights.count = light_state.size();
    f.lights.x = light_x.data();
    f.lights.y = light_y.data();
    f.lights.state = light_state.data();
    return f;
}

StrajnetBackend parse_backend(const char *s) {
    if (!std::strcmp(s, "cpu")) return STRAJNET_BACKEND_CPU;
    if (!std::strcmp(s, "gpu")) return STRAJNET_BACKEND_GPU;
    if (!std::strcmp(s, "auto")) return STRAJNET_BACKEND_AUTO;
    throw std::runtime_error(std::string("--backend is cpu, gpu or auto, not ") + s);
}

void require(bool ok, const std::string &what) {
    if (!ok) throw std::runtime_error("check failed: " + what);
}

int run(int argc, char **argv) {
    StrajnetModelOptions options;
    check(strajnet_model_options_default(&options), "strajnet_model_options_default");
    options.backend = STRAJNET_BACKEND_CPU;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!std::strcmp(argv[i], "--backend")) options.backend = parse_backend(argv[i + 1]);
        else if (!std::strcmp(argv[i], "--seed")) options.seed = std::strtoull(argv[i + 1], nullptr, 10);
        else throw std::runtime_error(std::string("unknown flag ") + argv[i]);
    }

    // A UTM-sized world frame: f64 keeps these positions to the centimetre.
    const double ox = 500000.0, oy = 4100000.0;
    Agents agents;
    agents.add(1, 100, ox, oy, 0.3f, 8.0f, 4.8f, 2.0f, H);                   // the ego, 8 m/s
    agents.add(1, 101, ox + 20 * std::cos(0.3), oy + 20 * std::sin(0.3), 0.3f, 7.0f, 4.5f, 1.9f, H);  // ahead
    agents.add(2, 102, ox + 10, oy + 12, -1.2f, 1.4f, 0.8f, 0.8f, 6);         // a pedestrian, seen for 0.6 s
    agents.add(3, 103, ox - 15, oy + 4, 0.3f, 5.0f, 1.8f, 0.7f, H);           // a cyclist behind
    Map map;
    const double c = std::cos(0.3), s = std::sin(0.3);
    map.polyline(1, 2, ox - 60 * c, oy - 60 * s, 2 * c, 2 * s, 80);                         // lane centre
    map.polyline(2, 15, ox - 60 * c + 4 * s, oy - 60 * s - 4 * c, 2 * c, 2 * s, 80);        // road edges
    map.polyline(3, 15, ox - 60 * c - 8 * s, oy - 60 * s + 8 * c, 2 * c, 2 * s, 80);
    map.polyline(4, 18, ox + 35 * c + 4 * s, oy + 35 * s - 4 * c, -1.5 * s, 1.5 * c, 9);    // crosswalk
    std::vector<double> light_x{ox + 33 * c}, light_y{oy + 33 * s};
    std::vector<int32_t> light_state{4};  // stop
    StrajnetFrame frame = view(agents, map, light_x, light_y, light_state);

    StrajnetModel *raw_model = nullptr;
    check(strajnet_model_load(&options, &raw_model), "strajnet_model_load");
    Model model(raw_model);
    StrajnetModelInfo info;
    check(strajnet_model_info(model.get(), &info), "strajnet_model_info");
    std::printf("model: %zu parameters on %s (%s)\n", info.parameters, info.device, info.weights);

    StrajnetSession *raw_session = nullptr;
    check(strajnet_session_new(model.get(), &raw_session), "strajnet_session_new");
    Session session(raw_session);
    check(strajnet_session_run_frame(session.get(), &frame), "strajnet_session_run_frame");

    StrajnetGeoref *raw_georef = nullptr;
    check(strajnet_georef_new(&frame, info.preset, &raw_georef), "strajnet_georef_new");
    Georef georef(raw_georef);

    // The ego, the car ahead, the pedestrian, 30 m ahead, and a point 1 km away (off the grid).
    const std::vector<StrajnetPoint> points{
        {ox, oy}, {agents.x[2 * H - 1], agents.y[2 * H - 1]}, {ox + 10, oy + 12}, {ox + 30 * c, oy + 30 * s}, {ox + 1000, oy}};
    const char *names[] = {"ego", "car ahead", "pedestrian", "30 m ahead", "1 km away"};
    std::vector<float> observed(points.size()), occluded(points.size());
    std::vector<StrajnetPoint> flow(points.size());
    for (size_t waypoint : {size_t(0), size_t(3), size_t(7)}) {
        StrajnetPointQuery query{0, waypoint, points.data(), points.size()};
        check(strajnet_occupancy_at(georef.get(), session.get(), &query, observed.data(), occluded.data()),
              "strajnet_occupancy_at");
        check(strajnet_flow_at(georef.get(), session.get(), &query, flow.data()), "strajnet_flow_at");
        std::printf("waypoint %zu (%zu s ahead):\n", waypoint, waypoint + 1);
        for (size_t i = 0; i < points.size(); i++) {
            StrajnetCell cell;
            check(strajnet_georef_world_to_cell(georef.get(), STRAJNET_GRID_OUTPUT, points[i], &cell), "world_to_cell");
            std::printf("  %-11s (%.2f, %.2f) cell (%6.1f, %6.1f): observed %.4f, occluded %.4f, flow (%+.3f, %+.3f) m\n",
                        names[i], points[i].x, points[i].y, cell.row, cell.col, observed[i], occluded[i], flow[i].x,
                        flow[i].y);
            require(observed[i] >= 0 && observed[i] <= 1 && occluded[i] >= 0 && occluded[i] <= 1,
                    "probabilities in [0, 1]");
            StrajnetPoint back;
            check(strajnet_georef_cell_to_world(georef.get(), STRAJNET_GRID_OUTPUT, cell, &back), "cell_to_world");
            require(std::hypot(back.x - points[i].x, back.y - points[i].y) < 1e-6, "world -> cell -> world");
        }
        require(observed.back() == 0 && occluded.back() == 0 && flow.back().x == 0 && flow.back().y == 0,
                "nothing predicted 1 km away");
    }
    StrajnetCell ego_cell;
    check(strajnet_georef_world_to_cell(georef.get(), STRAJNET_GRID_OUTPUT, points[0], &ego_cell), "world_to_cell");
    require(std::fabs(ego_cell.row - 192) < 1e-9 && std::fabs(ego_cell.col - 128) < 1e-9, "the ego at row 192, column 128");

    // A stack's bug: NaN in a valid state. Refused, naming the field; the model is untouched.
    agents.x[3] = NAN;
    StrajnetFrame bad = view(agents, map, light_x, light_y, light_state);
    StrajnetStatus status = strajnet_session_run_frame(session.get(), &bad);
    std::printf("a frame with NaN in agents/x: %s: %s\n", strajnet_status_name(status), strajnet_last_error());
    require(status == STRAJNET_ERROR_FRAME && std::strstr(strajnet_last_error(), "agents/x"), "the NaN named");
    std::printf("frame: all checks passed\n");
    return 0;
}

}  // namespace

int main(int argc, char **argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception &e) {
        std::fprintf(stderr, "frame: %s\n", e.what());
        return 1;
    }
}
