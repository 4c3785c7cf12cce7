"""An evoadapt client in Python, from the .proto files alone: it asks the coordinator what it speaks,
submits a small campaign, follows it to the end, and reads the best genome's history and lineage.

    python3 -m pip install grpcio grpcio-tools
    python3 examples/python/campaign.py 127.0.0.1:50051 [--token TOKEN]

The stubs are generated from proto/proto/evoadapt/v1/*.proto into a temporary directory at start, so
nothing generated is kept in the repository. Exits non-zero (with the gRPC status) on any failure.
"""

import argparse
import pathlib
import sys
import tempfile

from grpc_tools import protoc

import grpc

ROOT = pathlib.Path(__file__).resolve().parents[2]
PROTOS = ROOT / "proto" / "proto"


def generate_stubs(into):
    files = sorted(str(p.relative_to(PROTOS)) for p in (PROTOS / "evoadapt" / "v1").glob("*.proto"))
    code = protoc.main(["protoc", f"-I{PROTOS}", f"--python_out={into}", f"--grpc_python_out={into}", *files])
    if code != 0:
        sys.exit(f"protoc failed with {code}")
    sys.path.insert(0, str(into))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("address", help="host:port of a plaintext coordinator")
    parser.add_argument("--token", help="the coordinator's bearer token, if it requires one")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as stubs:
        generate_stubs(stubs)
        from evoadapt.v1 import campaign_pb2 as pb
        from evoadapt.v1 import campaign_pb2_grpc as rpc

        metadata = [("authorization", f"Bearer {args.token}")] if args.token else []
        with grpc.insecure_channel(args.address) as channel:
            service = rpc.CampaignServiceStub(channel)
            info = service.GetInfo(pb.GetInfoRequest(), metadata=metadata, timeout=10)
            print(f"coordinator speaks {info.protocol_version} with simulator {info.sim_version}")

            # Unset optional fields take the documented defaults (elites 1, mutation 0.075, ...).
            spec = pb.CampaignSpec(name="python", seeds=[1, 2], presets=["tiny"],
                                   ga=pb.GaConfig(population=8, generations=3))
            created = service.CreateCampaign(pb.CreateCampaignRequest(spec=spec), metadata=metadata, timeout=30)
            print(f"campaign {created.campaign_id} with runs {list(created.run_ids)}")

            done = 0
            for progress in service.WatchCampaign(pb.WatchCampaignRequest(campaign_id=created.campaign_id),
                                                  metadata=metadata, timeout=120):
                if progress.evaluations_done < done:
                    sys.exit("progress went backwards")
                done = progress.evaluations_done
                if progress.finished:
                    break
            else:
                sys.exit("the stream ended before the campaign finished")
            print(f"finished: {done} of {progress.evaluations_total} evaluations")

            run_id = created.run_ids[0]
            history, token = [], ""
            while True:
                page = service.FitnessHistory(pb.HistoryRequest(run_id=run_id, page_size=2, page_token=token),
                                              metadata=metadata, timeout=10)
                history.extend(page.generations)
                token = page.next_page_token
                if not token:
                    break
            print("history:", " ".join(f"{g.generation}:{g.best_fitness:.4f}" for g in history))
            best = service.BestGenomes(pb.BestGenomesRequest(run_id=run_id, limit=1), metadata=metadata, timeout=10)
            genome = best.genomes[0]
            lineage = service.Lineage(pb.LineageRequest(genome_id=genome.genome_id), metadata=metadata, timeout=10)
            print(f"best genome {genome.genome_id} (fitness {genome.fitness:.4f}), "
                  f"lineage of {len(lineage.genomes)} genomes")
            if len(history) != 3 or done != progress.evaluations_total:
                sys.exit("unexpected answers")


if __name__ == "__main__":
    try:
        main()
    except grpc.RpcError as error:
        sys.exit(f"{error.code().name}: {error.details()}")
