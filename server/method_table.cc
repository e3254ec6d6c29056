#include "server/method_table.h"

namespace flatvpr::server {

const std::vector<MethodInfo>& Methods() {
  static const std::vector<MethodInfo>* const methods = new std::vector<MethodInfo>{
      {"/flatvpr.v1.SessionService/UploadSession", "UploadSession", Role::kWrite, CallKind::kStream},
      {"/flatvpr.v1.SessionService/ListSessions", "ListSessions", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.SessionService/GetSession", "GetSession", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.SessionService/DeleteSession", "DeleteSession", Role::kWrite, CallKind::kUnary},
      {"/flatvpr.v1.SessionService/GetSessionFrames", "GetSessionFrames", Role::kRead,
       CallKind::kStream},
      {"/flatvpr.v1.AdapterService/TrainAdapter", "TrainAdapter", Role::kWrite, CallKind::kUnary},
      {"/flatvpr.v1.AdapterService/ListAdapters", "ListAdapters", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.AdapterService/GetAdapter", "GetAdapter", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.AdapterService/DeleteAdapter", "DeleteAdapter", Role::kWrite, CallKind::kUnary},
      {"/flatvpr.v1.MapService/BuildMap", "BuildMap", Role::kWrite, CallKind::kUnary},
      {"/flatvpr.v1.MapService/ListMaps", "ListMaps", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.MapService/GetMap", "GetMap", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.MapService/DeleteMap", "DeleteMap", Role::kWrite, CallKind::kUnary},
      {"/flatvpr.v1.MapService/ExportMap", "ExportMap", Role::kRead, CallKind::kStream},
      {"/flatvpr.v1.MapService/ImportMap", "ImportMap", Role::kWrite, CallKind::kStream},
      {"/flatvpr.v1.JobService/WatchJob", "WatchJob", Role::kRead, CallKind::kStream},
      {"/flatvpr.v1.JobService/CancelJob", "CancelJob", Role::kWrite, CallKind::kUnary},
      {"/flatvpr.v1.JobService/GetJob", "GetJob", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.JobService/ListJobs", "ListJobs", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.QueryService/QueryPlace", "QueryPlace", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.QueryService/QueryPlaceStream", "QueryPlaceStream", Role::kRead,
       CallKind::kStream},
      {"/flatvpr.v1.QueryService/QueryPlaceSequence", "QueryPlaceSequence", Role::kRead,
       CallKind::kUnary},
      {"/flatvpr.v1.QueryService/QueryPlaceSequenceStream", "QueryPlaceSequenceStream",
       Role::kRead, CallKind::kStream},
      {"/flatvpr.v1.QueryService/Reconstruct", "Reconstruct", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.EvaluationService/EvaluateMap", "EvaluateMap", Role::kRead, CallKind::kUnary},
      {"/flatvpr.v1.PoseGraphService/OptimizePoseGraph", "OptimizePoseGraph", Role::kRead,
       CallKind::kUnary},
      {"/flatvpr.v1.LocalizationService/Localize", "Localize", Role::kRead, CallKind::kStream},
      {"/flatvpr.v1.AdminService/Backup", "Backup", Role::kAdmin, CallKind::kStream},
      {"/grpc.health.v1.Health/Check", "Check", Role::kRead, CallKind::kUnary, /*open=*/true},
      {"/grpc.health.v1.Health/Watch", "Watch", Role::kRead, CallKind::kStream, /*open=*/true},
      {"/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", "ServerReflectionInfo",
       Role::kRead, CallKind::kStream, /*open=*/true},
  };
  return *methods;
}

const MethodInfo* FindMethodByPath(std::string_view path) {
  for (const MethodInfo& method : Methods()) {
    if (method.path == path) return &method;
  }
  return nullptr;
}

const MethodInfo* FindMethodByName(std::string_view name) {
  for (const MethodInfo& method : Methods()) {
    if (!method.open && method.name == name) return &method;
  }
  return nullptr;
}

}  // namespace flatvpr::server
