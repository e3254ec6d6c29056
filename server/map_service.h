// flatvpr.v1.MapService: starts map builds (jobs), lists and deletes maps,
// exports and imports self-describing map files (core/map/map_codec.h).
//
// BuildMap reserves the map in storage (state BUILDING) and answers its id at
// once; the build job completes it (READY, also the job's result_id) or marks
// it FAILED. Maps that are not READY cannot be queried or exported
// (FAILED_PRECONDITION), and a BUILDING map cannot be deleted.
//
// Thread-safety: handlers run concurrently; shared state is in ServerState.
#ifndef FLATVPR_SERVER_MAP_SERVICE_H_
#define FLATVPR_SERVER_MAP_SERVICE_H_

#include "flatvpr/v1/maps.grpc.pb.h"
#include "core/map/map_codec.h"
#include "server/server_state.h"

namespace flatvpr::server {

// Export chunk size. The largest map file ImportMap accepts is
// ServerLimits::max_import_map_bytes.
inline constexpr size_t kMapFileChunkBytes = size_t{1} << 20;

class MapServiceImpl final : public v1::MapService::Service {
 public:
  explicit MapServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status BuildMap(grpc::ServerContext* context, const v1::BuildMapRequest* request,
                        v1::BuildMapResponse* response) override;
  grpc::Status ListMaps(grpc::ServerContext* context, const v1::ListMapsRequest* request,
                        v1::ListMapsResponse* response) override;
  grpc::Status GetMap(grpc::ServerContext* context, const v1::GetMapRequest* request,
                      v1::MapInfo* response) override;
  grpc::Status DeleteMap(grpc::ServerContext* context, const v1::DeleteMapRequest* request,
                         v1::DeleteMapResponse* response) override;
  grpc::Status ExportMap(grpc::ServerContext* context, const v1::ExportMapRequest* request,
                         grpc::ServerWriter<v1::MapFileChunk>* writer) override;
  grpc::Status ImportMap(grpc::ServerContext* context, grpc::ServerReader<v1::MapFileChunk>* reader,
                         v1::ImportMapResponse* response) override;

 private:
  // The API view of a stored map (from its row: no map file is read).
  static void ToProto(const storage::MapInfo& info, v1::MapInfo* out);

  ServerState* state_;
};

// The metadata an imported map file carries (provenance, build parameters,
// the adapter's parameters) is what a built map would store: JSON objects
// of bounded size whose strings are printable UTF-8 (no control or
// bidirectional characters), with a provenance.session_name of at most
// storage::kMaxNameBytes. InvalidArgument naming the field otherwise;
// FailedPrecondition for an adapter of a newer format than this server reads.
absl::Status ValidateImportedMetadata(const map::MapFileContents& contents);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_MAP_SERVICE_H_
